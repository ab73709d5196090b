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
            Sampling::Every(n) => index.is_multiple_of(n.max(1)),
            Sampling::Fps(fps) => {
                let period = 1.0 / fps;
                // Half a microsecond of slack absorbs rounding in rational time bases.
                let due = self.next_time.is_none_or(|t| time_s >= t - 5e-7);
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

    /// Whether a frame at `time_s`, whose predecessor in presentation order is at `prev_s`,
    /// may still be taken once it reaches [`Sampler::take`] (frames between now and then taken
    /// as the grid says). False only when it certainly will not be, so that a decoder can skip
    /// decoding it: before the next time due, or with no point of the time grid in
    /// (`prev_s`, `time_s`]. Frames far ahead of the grid, the first frame and index-based
    /// sampling are never ruled out.
    pub fn may_take(&self, time_s: f64, prev_s: f64) -> bool {
        let Sampling::Fps(fps) = self.sampling else { return true };
        let Some(next) = self.next_time else { return true };
        let period = 1.0 / fps;
        if time_s < next - 5e-7 {
            return false; // the time due only moves forward
        }
        if time_s > next + 4.0 * period {
            return true;
        }
        // The last grid point the frame reaches (with the same slack as `take`).
        let g = next + ((time_s + 5e-7 - next) / period).floor() * period;
        g > prev_s + 5e-7
    }

    /// Whether index-based sampling (`Every(n)`, n > 1) decides: then [`Sampler::may_take_index`]
    /// answers for a frame whose index is known ahead, and [`Sampler::may_take`] never rules
    /// one out.
    pub fn by_index(&self) -> bool {
        matches!(self.sampling, Sampling::Every(n) if n > 1)
    }

    /// Whether the frame that will get this index may be taken: false only for the frames
    /// between index-based sampling's every Nth.
    pub fn may_take_index(&self, index: u64) -> bool {
        match self.sampling {
            Sampling::Every(n) => index.is_multiple_of(n.max(1)),
            _ => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn may_take_rules_out_only_frames_the_sampler_does_not_take() {
        // 25 fps at 5, 30000/1001 fps at 2 and 7, and a rate that does not divide the frame rate.
        for (rate, fps) in [(25.0, 5.0), (30000.0 / 1001.0, 2.0), (30000.0 / 1001.0, 7.0), (25.0, 3.0), (50.0, 25.0)] {
            let d = 1.0 / rate;
            let mut s = Sampler::new(Sampling::Fps(fps));
            let (mut ruled_out, mut taken) = (0, 0);
            for i in 0..600u64 {
                let t = i as f64 * d;
                // Asked with the sampler as it stands now and as it stood a few frames earlier
                // (a decoder decides at packet time, frames ahead of what the sampler has seen).
                let may = s.may_take(t, t - d);
                let take = s.take(i, t);
                assert!(may || !take, "{rate} fps at {fps}: frame {i} ruled out but taken");
                ruled_out += usize::from(!may);
                taken += usize::from(take);
            }
            assert!(ruled_out + taken >= 590, "{rate} fps at {fps}: {ruled_out} ruled out, {taken} taken of 600");
        }
        // Stale: the sampler has seen frames up to 0.2 s; frames up to 0.6 s ahead are judged on
        // the grid it will follow.
        let mut s = Sampler::new(Sampling::Fps(5.0));
        for i in 0..=5u64 {
            s.take(i, i as f64 / 25.0);
        }
        let ahead: Vec<u64> = (6..16u64).filter(|&i| s.may_take(i as f64 / 25.0, (i - 1) as f64 / 25.0)).collect();
        assert_eq!(ahead, vec![10, 15]);
        // Never ruled out: the first frame, frames far ahead (a gap may restart the grid),
        // index-based sampling.
        assert!(Sampler::new(Sampling::Fps(5.0)).may_take(0.04, 0.0));
        assert!(s.may_take(3.04, 3.0));
        assert!(Sampler::new(Sampling::Every(5)).may_take(0.04, 0.0));
    }

    #[test]
    fn may_take_index_rules_out_only_frames_every_n_does_not_take() {
        for n in [1u64, 2, 3, 5, 7] {
            let mut s = Sampler::new(Sampling::Every(n));
            assert_eq!(s.by_index(), n > 1);
            for i in 0..100u64 {
                let may = s.may_take_index(i);
                assert_eq!(may, s.take(i, i as f64 / 25.0), "every {n}: frame {i}");
            }
        }
        // Other samplings never rule a frame out by its index.
        for sampling in [Sampling::All, Sampling::Fps(5.0)] {
            let s = Sampler::new(sampling);
            assert!(!s.by_index() && (0..50).all(|i| s.may_take_index(i)));
        }
    }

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
        let taken: Vec<f64> = times.iter().enumerate().filter(|(i, &t)| s.take(*i as u64, t)).map(|(_, &t)| t).collect();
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
