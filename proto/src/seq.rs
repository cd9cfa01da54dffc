//! MAVLink sequence numbers of one sender, read the way a link monitor must: a frame that
//! comes late or twice is not a loss of 255 frames.

/// Counts lost, duplicated and late frames from one sender's 8-bit sequence numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SeqTracker {
    #[serde(skip)]
    last: Option<u8>,
    /// Frames that never arrived (holes in the sequence, less the ones that came late).
    pub lost: u64,
    /// The same sequence number twice in a row.
    pub duplicates: u64,
    /// Frames that arrived after a later one (counted against `lost` when they fill a hole).
    pub reordered: u64,
}

/// A step back of up to this many frames is a late frame; more is a restart of the sender.
const REORDER_WINDOW: u8 = 64;

impl SeqTracker {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn observe(&mut self, seq: u8) {
        let Some(last) = self.last else {
            self.last = Some(seq);
            return;
        };
        let ahead = seq.wrapping_sub(last);
        if ahead == 0 {
            self.duplicates += 1;
        } else if ahead < 128 {
            self.lost += u64::from(ahead - 1);
            self.last = Some(seq);
        } else if last.wrapping_sub(seq) <= REORDER_WINDOW {
            // A frame from behind the newest one: it fills a hole counted as lost.
            self.reordered += 1;
            self.lost = self.lost.saturating_sub(1);
        } else {
            // Too far back to be late: the sender restarted its counter.
            self.last = Some(seq);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seqs: &[u8]) -> SeqTracker {
        let mut t = SeqTracker::new();
        for &s in seqs {
            t.observe(s);
        }
        t
    }

    #[test]
    fn holes_duplicates_and_late_frames() {
        assert_eq!(run(&[250, 253, 2]).lost, 2 + 4);
        let t = run(&[1, 2, 2, 3]);
        assert_eq!((t.lost, t.duplicates), (0, 1));
        // 4 arrives after 5: one hole opened, then filled.
        let t = run(&[3, 5, 4, 6]);
        assert_eq!((t.lost, t.reordered), (0, 1));
        // A restart far behind the newest is neither lost nor late.
        let t = run(&[200, 201, 100, 101]);
        assert_eq!((t.lost, t.reordered, t.duplicates), (0, 0, 0));
    }
}
