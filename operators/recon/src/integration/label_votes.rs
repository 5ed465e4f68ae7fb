//! Per-voxel semantic label evidence: two candidate labels with vote counts.
//!
//! Eq. 4.9 of the thesis averages label *colours*; two classes seen from different views then
//! blend into a colour of no class. A voxel here keeps votes instead and is given the label with
//! most votes; the palette colour of eq. 4.9 is applied to that winning label afterwards
//! ([`crate::LabelPalette`]).
//!
//! The two slots run the Misra–Gries frequent-items summary with k = 2 counters: a vote for a
//! label already held increments its count; a vote for a new label takes an empty slot, or, when
//! both slots are taken, decrements both. Any label seen in more than a third of a voxel's
//! observations is guaranteed to hold a slot, and a label seen in more than half of them wins.
//! Counts are `u8`; when one would pass 255 both are halved first, which keeps their ratio.

/// The label id that means "no label" in label images and meshes (`u16::MAX`).
pub const NO_LABEL: u16 = u16::MAX;

/// Two candidate labels and their vote counts (6 bytes). A slot with count 0 is empty.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LabelVotes {
    labels: [u16; 2],
    counts: [u8; 2],
}

impl LabelVotes {
    /// No votes yet.
    pub const EMPTY: LabelVotes = LabelVotes { labels: [NO_LABEL; 2], counts: [0; 2] };

    /// Adds one observation of `label` (callers filter out [`NO_LABEL`]).
    pub fn vote(&mut self, label: u16) {
        for slot in 0..2 {
            if self.counts[slot] > 0 && self.labels[slot] == label {
                if self.counts[slot] == u8::MAX {
                    self.counts[0] /= 2;
                    self.counts[1] /= 2;
                }
                self.counts[slot] += 1;
                return;
            }
        }
        for slot in 0..2 {
            if self.counts[slot] == 0 {
                self.labels[slot] = label;
                self.counts[slot] = 1;
                return;
            }
        }
        // Both slots hold other labels: the Misra–Gries decrement.
        self.counts[0] -= 1;
        self.counts[1] -= 1;
    }

    /// The label with most votes (on a tie, the smaller id, so the result does not depend on
    /// the order slots were filled); `None` without votes.
    pub fn winner(&self) -> Option<u16> {
        match (self.counts[0] > 0, self.counts[1] > 0) {
            (false, false) => None,
            (true, false) => Some(self.labels[0]),
            (false, true) => Some(self.labels[1]),
            (true, true) => {
                let a = (self.counts[0], std::cmp::Reverse(self.labels[0]));
                let b = (self.counts[1], std::cmp::Reverse(self.labels[1]));
                Some(if a >= b { self.labels[0] } else { self.labels[1] })
            }
        }
    }

    /// The candidates with their counts, empty slots left out.
    pub fn candidates(&self) -> impl Iterator<Item = (u16, u8)> + '_ {
        (0..2).filter(|&s| self.counts[s] > 0).map(|s| (self.labels[s], self.counts[s]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn majority_label_wins_whatever_the_order() {
        let mut votes = LabelVotes::EMPTY;
        for label in [7, 3, 7, 9, 7, 3, 7] {
            votes.vote(label);
        }
        assert_eq!(votes.winner(), Some(7));
    }

    #[test]
    fn label_in_a_third_of_votes_keeps_a_slot() {
        let mut votes = LabelVotes::EMPTY;
        // 4 of 10 votes for 5, the rest spread over three other labels.
        for label in [1, 5, 2, 5, 3, 5, 1, 5, 2, 3] {
            votes.vote(label);
        }
        assert!(votes.candidates().any(|(l, _)| l == 5), "{votes:?}");
    }

    #[test]
    fn counts_saturate_by_halving_and_keep_the_leader() {
        let mut votes = LabelVotes::EMPTY;
        for i in 0..2000 {
            votes.vote(if i % 3 == 0 { 2 } else { 1 });
        }
        assert_eq!(votes.winner(), Some(1));
        let counts: Vec<u8> = votes.candidates().map(|(_, c)| c).collect();
        assert_eq!(counts.len(), 2);
    }

    #[test]
    fn empty_votes_have_no_winner_and_ties_pick_the_smaller_id() {
        assert_eq!(LabelVotes::EMPTY.winner(), None);
        let mut votes = LabelVotes::EMPTY;
        votes.vote(9);
        votes.vote(4);
        assert_eq!(votes.winner(), Some(4));
    }
}
