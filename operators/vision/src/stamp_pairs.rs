//! Joining messages that belong together by their time stamp: an image, its masks, its class
//! map arrive on separate inputs, in any interleaving, and are processed together once all the
//! wired ones with one stamp are in. Incomplete sets are dropped oldest first when more than
//! `capacity` stamps wait (a producer that skipped a frame must not stall the others).

use std::collections::VecDeque;

use cellflow_api::MessageBuf;

pub struct StampPairs {
    slots: usize,
    capacity: usize,
    pending: VecDeque<(u64, Vec<Option<MessageBuf>>)>,
    dropped: u64,
}

impl StampPairs {
    /// Sets of `slots` messages; at most `capacity` incomplete stamps wait.
    pub fn new(slots: usize, capacity: usize) -> StampPairs {
        StampPairs { slots, capacity: capacity.max(1), pending: VecDeque::new(), dropped: 0 }
    }

    /// Adds the message of `slot` with `stamp`; returns the whole set when it is complete.
    /// A second message for a filled slot replaces the first.
    pub fn insert(&mut self, slot: usize, stamp: u64, message: MessageBuf) -> Option<Vec<MessageBuf>> {
        let at = match self.pending.iter().position(|(s, _)| *s == stamp) {
            Some(at) => at,
            None => {
                if self.pending.len() >= self.capacity {
                    self.pending.pop_front();
                    self.dropped += 1;
                }
                self.pending.push_back((stamp, vec![None; self.slots]));
                self.pending.len() - 1
            }
        };
        self.pending[at].1[slot] = Some(message);
        if self.pending[at].1.iter().all(Option::is_some) {
            let (_, set) = self.pending.remove(at).expect("found");
            return Some(set.into_iter().map(|m| m.expect("complete")).collect());
        }
        None
    }

    /// Incomplete sets dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_api::schemas::Text;

    #[test]
    fn sets_complete_in_any_order_and_stale_ones_go() {
        let mut p = StampPairs::new(2, 2);
        assert!(p.insert(1, 10, Text::build("masks 10", 10)).is_none());
        assert!(p.insert(0, 20, Text::build("image 20", 20)).is_none());
        let set = p.insert(0, 10, Text::build("image 10", 10)).unwrap();
        assert_eq!(set.len(), 2);
        // Stamps 20, 30 pending; 40 pushes 20 out.
        assert!(p.insert(0, 30, Text::build("image 30", 30)).is_none());
        assert!(p.insert(0, 40, Text::build("image 40", 40)).is_none());
        assert_eq!(p.dropped(), 1);
        assert!(p.insert(1, 20, Text::build("masks 20", 20)).is_none(), "20 was dropped");
        assert!(p.insert(1, 40, Text::build("masks 40", 40)).is_some());
    }
}
