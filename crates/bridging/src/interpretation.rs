//! Where the paper is silent or ambiguous, the choice made here, in one place.
//!
//! Each choice names the [`crate::TaskConfig`] field (or type) that varies it, if any.
//!
//! 1. **Action encoding.** 9 actions, index `3 * ix + iy`, `ix, iy in {backward, hold,
//!    forward}`; hold is 4 ([`crate::Action`]).
//! 2. **Diagonal moves.** `step` along each axis, so a diagonal covers `step * sqrt(2)`;
//!    `TaskConfig::diagonal = normalized` makes every move exactly `step`.
//! 3. **Map edge.** A move that would leave `[0,1]^2` is clamped to the edge (the agent
//!    slides along it); targets only take moves that keep them inside.
//! 4. **Order within a step.** Agents move, then the targets move (independently of the
//!    agents), then the graph, coverage and reward are computed on the new state. An episode
//!    of 100 decisions therefore scores 100 states; time-step coverage is the share of those
//!    with a T1-T2 path.
//! 5. **Target motion `U_T`.** T1 then T2 each take one uniformly random move among the 8
//!    non-hold moves that keep it inside the map and keep the separation in
//!    `[target_min_sep, target_max_sep]` (0.5, 0.7); with none, it holds. Initial positions are
//!    uniform over the map, redrawn until the separation is in range. Targets can start
//!    anywhere, including near the agents' bases (`TaskConfig::target_motion`).
//! 6. **Edges.** `distance <= comm_range` (inclusive), Euclidean, the same range for agents
//!    and targets; T1-T2 directly within range counts as linked.
//! 7. **Observation.** A node's neighborhood includes itself; node ids are 1..N for agents,
//!    N+1 and N+2 for T1 and T2 (the paper's Table shows target id 4 with three agents);
//!    last action is 4 (hold) before the first decision; features are raw (unnormalized).
//! 8. **Reward.** `P_cent` is the distance between the agents' centroid and the targets'
//!    centroid; `R_base` counts all `N + 2` nodes; the path bonus replaces the other terms
//!    (the paper's case split), `TaskConfig::path_bonus` = 100.
//! 9. **Algorithm 1's points.** "Evenly space |I| x-values between x1 and x2" read as
//!    `|I|` points strictly between the targets (`heuristic-paper`); the literal reading, with
//!    the targets' own positions among the points, is `heuristic-paper-literal`
//!    ([`crate::heuristic`]). The discretized direction uses 8 sectors of 45 degrees.
//! 10. **Start positions for N != 3.** A column at x = 0.1, 0.1 apart, centred on y = 0.52
//!     ([`crate::config::default_starts`]).
//! 11. **Lost agents.** An inactive agent has no edges and does not move; it still counts in
//!     `|V|` but not in the agents' centroid.
//!
//! **K >= 2 targets** (the paper's future work; `TaskConfig::target_count`, default 2, where
//! every item above holds unchanged):
//!
//! 12. **Objective and coverage.** The targets must form one network through the agents (or
//!     directly): a step is *linked* when every target is connected to every other, i.e.
//!     all K are in one component of `G(t)`. Time-step coverage is the share of linked
//!     steps; the smoother *pairs* figure is the share of the `K (K - 1) / 2` target pairs
//!     that are connected, averaged over steps.
//! 13. **Reward.** `B_path` when linked; otherwise `B_path * pairs + R_base - P_cent`, with
//!     `P_cent` measured to the centroid of all K targets ([`crate::reward`]). Each pair
//!     joined earns its share of the bonus, so partial progress is rewarded on the bonus'
//!     scale, which the paper's `R_base - P_cent` (within [-1.5, 1]) cannot express; at
//!     K = 2 `pairs` is 0 whenever unlinked and this is the paper's reward exactly.
//! 14. **Target motion.** Per pair of targets: no two closer than `target_min_sep`, and
//!     each target `k >= 1` within `target_max_sep` of its partner `k - 1` (a chain, so the
//!     group stays together without asking every pair to be within 0.7, which more than a
//!     few targets could not satisfy). Targets move in index order, each against the
//!     others' latest positions. Initial positions: T1, T2 as in item 5, then each further
//!     target by rejection against those before it (a hard cap keeps an unsatisfiable
//!     choice of separations from looping; the last draw is kept). Orbits space K targets
//!     evenly on the circle; scripted and static motions give one path or position per
//!     target ([`crate::targets`]).
//! 15. **Node ids and observed targets.** Target `k` has id `N + 1 + k`; a node's features
//!     carry the positions of its two nearest targets, lower index first (T1 and T2 at
//!     K = 2) ([`crate::observation`]).
//! 16. **The K-target heuristic** places relays along the targets' minimum spanning tree
//!     and assigns agents with an exact method up to 64 agents and a sparse greedy with
//!     repair above ([`crate::relay_tree`]); at K = 2 and up to 64 agents it is `heuristic`.
//! 17. **The K-target bound** counts a step only if all targets are reachable in the box
//!     graph, the reachable agents are enough relays for the targets' Steiner tree, and (up
//!     to 12 agents) every pair passes the exact two-target test ([`crate::oracle`]). At
//!     K = 2 it is the two-target bound.
