//! Which decoded frames go on to analysis.

/// Frame sampling: all frames, every Nth frame, or a target analysis rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sampling {
    All,
    /// Every Nth frame by index (1 = all), starting with frame 0.
    Every(u64),
    /// A target rate in frames per second of video time, chosen by timestamp, so that it is
    /// right for variable-frame-rate video too.
    Fps(f64),
}

/// Decides frame by frame whether a frame is taken.
#[derive(Clone, Debug)]
pub struct Sampler {
    sampling: Sampling,
    next_time: Option<f64>,
}

impl Sampler {
    pub fn new(sampling: Sampling) -> Self {
        Sampler { sampling, next_time: None }
    }

    /// Whether the frame with this index and presentation time is taken. Frames must be
    /// offered in presentation order.
    pub fn take(&mut self, index: u64, time_s: f64) -> bool {
        match self.sampling {
            Sampling::All => true,
            Sampling::Every(n) => index % n.max(1) == 0,
            Sampling::Fps(fps) => {
                let period = 1.0 / fps;
                // Half a microsecond of slack absorbs rounding in rational time bases.
                let due = self.next_time.map_or(true, |t| time_s >= t - 5e-7);
                if due {
                    let mut next = self.next_time.unwrap_or(time_s) + period;
                    if next <= time_s {
                        // A gap in the video: restart the grid at this frame.
                        next = time_s + period;
                    }
                    self.next_time = Some(next);
                }
                due
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_sampling_takes_every_fifth_frame_of_25fps() {
        let mut s = Sampler::new(Sampling::Fps(5.0));
        let taken: Vec<u64> = (0..26).filter(|&i| s.take(i, i as f64 / 25.0)).collect();
        assert_eq!(taken, vec![0, 5, 10, 15, 20, 25]);
    }

    #[test]
    fn fps_sampling_follows_timestamps_of_variable_rate_video() {
        // 10 fps for one second, then 50 fps: a 5 fps grid must still land every 0.2 s.
        let mut times: Vec<f64> = (0..10).map(|i| i as f64 * 0.1).collect();
        times.extend((0..50).map(|i| 1.0 + i as f64 * 0.02));
        let mut s = Sampler::new(Sampling::Fps(5.0));
        let taken: Vec<f64> =
            times.iter().enumerate().filter(|(i, &t)| s.take(*i as u64, t)).map(|(_, &t)| t).collect();
        assert_eq!(taken.len(), 10);
        for w in taken.windows(2) {
            assert!((w[1] - w[0] - 0.2).abs() < 0.021, "{taken:?}");
        }
    }

    #[test]
    fn fps_sampling_restarts_after_a_gap() {
        let mut s = Sampler::new(Sampling::Fps(1.0));
        assert!(s.take(0, 0.0));
        assert!(s.take(1, 10.0));
        assert!(!s.take(2, 10.5));
        assert!(s.take(3, 11.0));
    }

    #[test]
    fn every_n_sampling_is_by_index() {
        let mut s = Sampler::new(Sampling::Every(3));
        let taken: Vec<u64> = (0..10).filter(|&i| s.take(i, 0.0)).collect();
        assert_eq!(taken, vec![0, 3, 6, 9]);
    }
}
