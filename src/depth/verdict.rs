//! The verdict rules: the paper's eq. 3 on segmented point counts, its
//! Algorithm 1 (fusing the detector's front and back frames with the point
//! cloud), and a stability filter so a verdict changes only after k
//! consistent frames.

/// What lies ahead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    #[default]
    None,
    Upstairs,
    Downstairs,
}

/// Eq. 3's thresholds (the paper: T1 = 0.4, T2 = 0.8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eq3Thresholds {
    pub t1: f32,
    pub t2: f32,
}

impl Default for Eq3Thresholds {
    fn default() -> Self {
        Eq3Thresholds { t1: 0.4, t2: 0.8 }
    }
}

/// Eq. 3: upstairs when both the vertical (L1) and the horizontal (L2)
/// share of the L points exceed T1; downstairs when the horizontal share
/// exceeds T2. A flat floor that is mostly segmented as one horizontal
/// cluster passes the downstairs test too: eq. 3 alone cannot tell them
/// apart, which is why `stage` decides by tread levels.
pub fn eq3_verdict(vertical_l1: usize, horizontal_l2: usize, total_l: usize, th: &Eq3Thresholds) -> Verdict {
    if total_l == 0 {
        return Verdict::None;
    }
    let (v, hz) = (vertical_l1 as f32 / total_l as f32, horizontal_l2 as f32 / total_l as f32);
    if v > th.t1 && hz > th.t1 {
        Verdict::Upstairs
    } else if hz > th.t2 {
        Verdict::Downstairs
    } else {
        Verdict::None
    }
}

/// Algorithm 1: keep the detector's verdict when its front (F) and back (B)
/// frames agree on stairs; otherwise F when the point cloud (P) agrees with
/// F, else B.
pub fn fuse_algorithm1(front: Verdict, back: Verdict, point_cloud: Verdict) -> Verdict {
    if back == front && back != Verdict::None {
        back
    } else if point_cloud == front {
        front
    } else {
        back
    }
}

/// A verdict that changes only after `k` consecutive frames agree on the new
/// one. Until the first `k` agreeing frames it has no verdict at all
/// (published as "unknown"): a start-up is not evidence of flat ground.
#[derive(Debug, Clone)]
pub struct StableVerdict {
    k: u32,
    current: Verdict,
    candidate: Verdict,
    count: u32,
    settled: bool,
}

impl StableVerdict {
    pub fn new(k: u32) -> StableVerdict {
        StableVerdict { k: k.max(1), current: Verdict::None, candidate: Verdict::None, count: 0, settled: false }
    }

    /// Feeds one frame's verdict; returns the stable one.
    pub fn push(&mut self, v: Verdict) -> Verdict {
        if self.settled && v == self.current {
            self.count = 0;
            return self.current;
        }
        if v == self.candidate && self.count > 0 {
            self.count += 1;
        } else {
            self.candidate = v;
            self.count = 1;
        }
        if self.count >= self.k {
            self.current = v;
            self.count = 0;
            self.settled = true;
        }
        self.current
    }

    pub fn current(&self) -> Verdict {
        self.current
    }

    /// Whether `k` frames have agreed at least once.
    pub fn settled(&self) -> bool {
        self.settled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq3_follows_the_paper() {
        let th = Eq3Thresholds::default();
        assert_eq!(eq3_verdict(45, 50, 100, &th), Verdict::Upstairs);
        assert_eq!(eq3_verdict(5, 85, 100, &th), Verdict::Downstairs);
        assert_eq!(eq3_verdict(30, 50, 100, &th), Verdict::None);
        assert_eq!(eq3_verdict(0, 0, 0, &th), Verdict::None);
    }

    #[test]
    fn algorithm1_cases() {
        use Verdict::*;
        assert_eq!(fuse_algorithm1(Upstairs, Upstairs, Downstairs), Upstairs);
        assert_eq!(fuse_algorithm1(Upstairs, Downstairs, Upstairs), Upstairs);
        assert_eq!(fuse_algorithm1(Upstairs, Downstairs, None), Downstairs);
        assert_eq!(fuse_algorithm1(None, None, Upstairs), None);
    }

    #[test]
    fn stability_needs_k_consistent_frames() {
        use Verdict::*;
        let mut s = StableVerdict::new(3);
        assert!(!s.settled());
        assert_eq!(s.push(Upstairs), None);
        assert_eq!(s.push(Upstairs), None);
        assert_eq!(s.push(Upstairs), Upstairs);
        assert!(s.settled());
        // A single contrary frame does not flip it; an interrupted run restarts.
        assert_eq!(s.push(Downstairs), Upstairs);
        assert_eq!(s.push(Upstairs), Upstairs);
        assert_eq!(s.push(Downstairs), Upstairs);
        assert_eq!(s.push(Downstairs), Upstairs);
        assert_eq!(s.push(Downstairs), Downstairs);
    }
}
