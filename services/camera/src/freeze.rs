//! A camera that freezes keeps handing over the same buffer. A live sensor's noise makes two
//! real frames differ somewhere, so a run of bit-identical frames means a stuck driver or
//! pipeline, whose frames would show the target where it was rather than where it is.

/// Every 61st byte: a prime stride samples every row and channel, and keeps the comparison far
/// below a millisecond for a 640x480 frame.
const STRIDE: usize = 61;

pub struct FreezeWatch {
    /// Frames identical to the one before that make a freeze; 0 watches nothing.
    limit: u32,
    previous: Vec<u8>,
    repeats: u32,
}

impl FreezeWatch {
    pub fn new(limit: u32) -> Self {
        Self {
            limit,
            previous: Vec::new(),
            repeats: 0,
        }
    }

    /// Takes the next frame's bytes; true once `limit` frames in a row repeated the one before.
    pub fn frozen(&mut self, pixels: &[u8]) -> bool {
        if self.limit == 0 {
            return false;
        }
        let sample = pixels.iter().step_by(STRIDE).copied();
        if self.previous.len() == pixels.len().div_ceil(STRIDE)
            && sample.clone().eq(self.previous.iter().copied())
        {
            self.repeats += 1;
        } else {
            self.previous.clear();
            self.previous.extend(sample);
            self.repeats = 0;
        }
        self.repeats >= self.limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limit_th_repeat_is_a_freeze_and_any_change_starts_over() {
        let mut watch = FreezeWatch::new(3);
        let mut frame = vec![7u8; 640 * 480 * 3];
        let verdicts: Vec<bool> = (0..4).map(|_| watch.frozen(&frame)).collect();
        assert_eq!(verdicts, [false, false, false, true]);
        // One sampled byte differs: a new picture.
        frame[STRIDE * 1000] = 8;
        assert!(!watch.frozen(&frame));
        assert!(!watch.frozen(&frame));
    }

    #[test]
    fn a_limit_of_zero_watches_nothing() {
        let mut watch = FreezeWatch::new(0);
        assert!((0..10).all(|_| !watch.frozen(&[1, 2, 3])));
    }
}
