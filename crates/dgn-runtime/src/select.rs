//! The action an agent takes from its Q-values: the bundle's `action_selection`.
//!
//! By default the first argmax. A bundle may ask instead for **co-located ranks**
//! (`"rule": "co_located_rank"`): an agent that has `r` agents of its own neighborhood
//! within `within` of it (Chebyshev distance, map units) *before* it in tie-break order
//! takes its `r`-th best action (0 = the argmax). Two agents at one point see the same
//! neighborhood but for their tie-breaks, so their Q-values rank the actions alike and the
//! rule sends them different ways; without it they mostly take one action and move as one
//! (training/README, "Co-located agents: ranked actions"). Everything the rule reads is in
//! the agent's one-hop neighborhood (members' positions, and tie-breaks, which are a
//! function of the node index: [`bridging::observation::tiebreak`]), so the ground station's
//! runtime and an onboard agent decide alike.
//!
//! Called by [`crate::DgnPolicy`] and by the controller's onboard agent.

use bridging::observation::tiebreak;
use bridging::{Point, ACTION_COUNT};

/// The rule names a manifest may give.
pub const RULES: [&str; 2] = ["argmax", "co_located_rank"];

/// How an agent takes its action from its Q-values.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Selection {
    /// The first argmax.
    #[default]
    Argmax,
    /// The `r`-th best action, `r` the agents within `within` that come before this one.
    CoLocatedRank { within: f64 },
}

impl Selection {
    /// Agent `me` at `at`'s rank among `others` (agents of its neighborhood, `(node, at)`;
    /// `me` itself is skipped): 0 under [`Selection::Argmax`].
    pub fn rank(&self, me: usize, at: Point, others: impl IntoIterator<Item = (usize, Point)>) -> usize {
        let Selection::CoLocatedRank { within } = *self else {
            return 0;
        };
        let key = |v: usize| (tiebreak(v), v);
        let mine = key(me);
        others
            .into_iter()
            .filter(|&(v, p)| v != me && (p.x - at.x).abs().max((p.y - at.y).abs()) < within)
            .filter(|&(v, _)| key(v).partial_cmp(&mine) == Some(std::cmp::Ordering::Less))
            .count()
    }
}

/// The index of the `rank`-th best of `q` (0 = the first argmax; equal values in index
/// order; a rank past the last action takes the last).
pub fn ranked(q: &[f32], rank: usize) -> usize {
    // Called for every agent at every decision: on the stack, no allocation.
    let n = q.len().min(ACTION_COUNT);
    let mut order: [usize; ACTION_COUNT] = std::array::from_fn(|i| i);
    // Stable: equal values keep index order, so rank 0 is the first argmax.
    order[..n].sort_by(|&a, &b| q[b].total_cmp(&q[a]));
    if n == 0 { 0 } else { order[rank.min(n - 1)] }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_zero_is_the_first_argmax() {
        assert_eq!(ranked(&[0.0, 3.0, 1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0), 1);
        assert_eq!(ranked(&[0.0, 3.0, 1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1), 3);
        assert_eq!(ranked(&[0.0, 3.0, 1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2), 2);
        assert_eq!(ranked(&[9.0, 8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0], 40), 8);
    }

    #[test]
    fn agents_at_one_point_get_distinct_ranks() {
        let sel = Selection::CoLocatedRank { within: 0.025 };
        let p = Point::new(0.4, 0.6);
        let group = [(0, p), (1, Point::new(0.41, 0.6)), (2, Point::new(0.4, 0.59)), (3, Point::new(0.5, 0.6))];
        let mut ranks: Vec<usize> = (0..3).map(|i| sel.rank(i, group[i].1, group)).collect();
        ranks.sort();
        assert_eq!(ranks, [0, 1, 2]);
        // The agent a step away is alone at its point.
        assert_eq!(sel.rank(3, group[3].1, group), 0);
        // The first in tie-break order keeps its argmax.
        let first = (0..3).min_by(|&a, &b| tiebreak(a).total_cmp(&tiebreak(b))).unwrap();
        assert_eq!(sel.rank(first, group[first].1, group), 0);
        assert_eq!(Selection::Argmax.rank(2, p, group), 0);
    }
}
