//! The 9 discrete actions, encoded as the paper does: two dimensions (x, y), three options
//! each (backward, hold, forward).
//!
//! Index = `3 * ix + iy` with `ix, iy` in `{0: backward, 1: hold, 2: forward}`, so
//! `0 = (-x, -y)`, `4 = hold`, `8 = (+x, +y)`. The same table is written into every policy
//! bundle's manifest, so a learned policy and this crate can never disagree on it.

use serde::{Deserialize, Serialize};

pub const ACTION_COUNT: usize = 9;

/// One agent's decision: where its next waypoint lies relative to where it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct Action(u8);

impl Action {
    pub const HOLD: Action = Action(4);

    /// All actions in index order.
    pub fn all() -> impl Iterator<Item = Action> {
        (0..ACTION_COUNT as u8).map(Action)
    }

    /// The action with index `i`, or `None` outside `0..9`.
    pub fn from_index(i: usize) -> Option<Action> {
        (i < ACTION_COUNT).then_some(Action(i as u8))
    }

    /// The action whose per-axis signs are `(dx, dy)`, each in `{-1, 0, 1}`.
    pub fn from_signs(dx: i8, dy: i8) -> Action {
        let ix = (dx.clamp(-1, 1) + 1) as u8;
        let iy = (dy.clamp(-1, 1) + 1) as u8;
        Action(3 * ix + iy)
    }

    pub fn index(self) -> usize {
        self.0 as usize
    }

    /// Per-axis direction signs `(dx, dy)`.
    pub fn signs(self) -> (i8, i8) {
        ((self.0 / 3) as i8 - 1, (self.0 % 3) as i8 - 1)
    }

    pub fn is_hold(self) -> bool {
        self == Action::HOLD
    }
}

impl TryFrom<u8> for Action {
    type Error = String;
    fn try_from(v: u8) -> Result<Self, String> {
        Action::from_index(v as usize).ok_or_else(|| format!("action {v} is not in 0..=8"))
    }
}

impl From<Action> for u8 {
    fn from(a: Action) -> u8 {
        a.0
    }
}

impl std::fmt::Display for Action {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_round_trips_and_hold_is_four() {
        for a in Action::all() {
            let (dx, dy) = a.signs();
            assert_eq!(Action::from_signs(dx, dy), a);
        }
        assert_eq!(Action::HOLD.signs(), (0, 0));
        assert_eq!(Action::from_index(0).unwrap().signs(), (-1, -1));
        assert_eq!(Action::from_index(8).unwrap().signs(), (1, 1));
        assert_eq!(Action::from_index(9), None);
    }
}
