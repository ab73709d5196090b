//! Process-wide allocator settings the binaries make at start.

/// Asks glibc's malloc for one arena. By default it gives each thread that allocates an arena
/// of its own (up to eight per core); frames pass from the decoder's thread to rayon's and the
/// tracker's, and memory freed in one arena is not reused by another, so the review's peak grew
/// with the video's length much more than its heap (measurements in docs/results/). A
/// `MALLOC_ARENA_MAX` in the environment is left to glibc. Does nothing on other C libraries.
pub fn one_malloc_arena() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
        // SAFETY: mallopt only sets a malloc parameter; called before any other thread exists.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, 1);
        }
    }
}
