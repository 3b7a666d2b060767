//! The communication graph `G(t) = (V, E(t))`: an edge between two nodes iff their
//! Euclidean distance is at most the communication range.
//!
//! Node numbering, used across the crate: agents are `0..n`, then T1 is `n`, T2 is `n + 1`
//! (and target `k` is `n + k` with K targets). A node marked inactive (a vehicle the
//! controller has lost) has no edges. Adjacency lists are sorted, so every traversal is
//! deterministic.
//!
//! [`Graph::build`] finds the edges through a spatial grid whose cells are a little wider
//! than the range: a node can only be within range of nodes in its own cell and the eight
//! around it, so building costs O(N·k) for N nodes with k neighbours each, not O(N^2). It
//! applies the very same test (`dist <= range`) to every candidate pair and sorts each list,
//! so it returns exactly the graph of [`Graph::build_brute_force`], the all-pairs reference
//! (a property test checks that on random layouts).

use crate::geometry::Point;
use std::collections::VecDeque;

/// Up to this many nodes the all-pairs loop is as fast as the grid (the paper's 5 nodes).
const GRID_MIN_NODES: usize = 16;

#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    adj: Vec<Vec<u32>>,
}

impl Graph {
    /// Builds the disk graph of `positions` at `range`; `active[v] == false` isolates `v`.
    /// `active` may be shorter than `positions`: missing entries count as active. Uses the
    /// spatial grid (module docs); a range that is not a positive finite number, or a
    /// layout too small to gain from a grid, takes the all-pairs loop.
    pub fn build(positions: &[Point], active: &[bool], range: f64) -> Graph {
        if positions.len() <= GRID_MIN_NODES || !(range.is_finite() && range > 0.0) {
            return Graph::build_brute_force(positions, active, range);
        }
        let n = positions.len();
        let is_active = |v: usize| active.get(v).copied().unwrap_or(true);
        // Nodes that are inactive or not finite have no edges (a NaN distance is never within
        // range) and stay out of the grid.
        let members: Vec<u32> = (0..n).filter(|&v| is_active(v) && positions[v].is_finite()).map(|v| v as u32).collect();
        let mut adj = vec![Vec::new(); n];
        near_pairs(positions, &members, range, |u, v| {
            if positions[u].dist(positions[v]) <= range {
                adj[u].push(v as u32);
                adj[v].push(u as u32);
            }
        });
        for list in &mut adj {
            list.sort_unstable();
        }
        Graph { adj }
    }

    /// The all-pairs construction, O(N^2): the reference [`Graph::build`] is tested against.
    pub fn build_brute_force(positions: &[Point], active: &[bool], range: f64) -> Graph {
        let n = positions.len();
        let is_active = |v: usize| active.get(v).copied().unwrap_or(true);
        let mut adj = vec![Vec::new(); n];
        for u in 0..n {
            if !is_active(u) {
                continue;
            }
            for v in (u + 1)..n {
                if is_active(v) && positions[u].dist(positions[v]) <= range {
                    adj[u].push(v as u32);
                    adj[v].push(u as u32);
                }
            }
        }
        Graph { adj }
    }

    pub fn node_count(&self) -> usize {
        self.adj.len()
    }

    pub fn edge_count(&self) -> usize {
        self.adj.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// Neighbors of `v` (without `v` itself), ascending.
    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.adj[v]
    }

    pub fn has_edge(&self, u: usize, v: usize) -> bool {
        self.adj[u].binary_search(&(v as u32)).is_ok()
    }

    /// Component label of every node (labels are the smallest node index in the component).
    pub fn component_labels(&self) -> Vec<usize> {
        let n = self.adj.len();
        let mut label = vec![usize::MAX; n];
        let mut queue = VecDeque::new();
        for s in 0..n {
            if label[s] != usize::MAX {
                continue;
            }
            label[s] = s;
            queue.push_back(s);
            while let Some(u) = queue.pop_front() {
                for &v in &self.adj[u] {
                    let v = v as usize;
                    if label[v] == usize::MAX {
                        label[v] = s;
                        queue.push_back(v);
                    }
                }
            }
        }
        label
    }

    /// `|C_max|`: the number of nodes in the largest connected component.
    pub fn largest_component(&self) -> usize {
        let labels = self.component_labels();
        let mut size = vec![0usize; labels.len()];
        for &l in &labels {
            size[l] += 1;
        }
        size.into_iter().max().unwrap_or(0)
    }

    /// A shortest path (fewest hops) from `a` to `b`, both ends included.
    pub fn shortest_path(&self, a: usize, b: usize) -> Option<Vec<usize>> {
        let n = self.adj.len();
        let mut prev = vec![usize::MAX; n];
        prev[a] = a;
        let mut queue = VecDeque::from([a]);
        while let Some(u) = queue.pop_front() {
            if u == b {
                let mut path = vec![b];
                let mut cur = b;
                while cur != a {
                    cur = prev[cur];
                    path.push(cur);
                }
                path.reverse();
                return Some(path);
            }
            for &v in &self.adj[u] {
                let v = v as usize;
                if prev[v] == usize::MAX {
                    prev[v] = u;
                    queue.push_back(v);
                }
            }
        }
        None
    }

    pub fn connected(&self, a: usize, b: usize) -> bool {
        self.shortest_path(a, b).is_some()
    }

    /// How the nodes `first..first + k` (the targets) are joined: whether all of them are in
    /// one component, and the share of their `k (k - 1) / 2` pairs that are connected
    /// (1 for `k < 2`).
    pub fn targets_joined(&self, first: usize, k: usize) -> (bool, f64) {
        if k < 2 {
            return (true, 1.0);
        }
        if k == 2 {
            // The paper's T1-T2 path test, as it always was.
            let linked = self.connected(first, first + 1);
            return (linked, if linked { 1.0 } else { 0.0 });
        }
        let labels = self.component_labels();
        let mut per_component: Vec<(usize, usize)> = Vec::new();
        for v in first..first + k {
            match per_component.iter_mut().find(|(l, _)| *l == labels[v]) {
                Some((_, c)) => *c += 1,
                None => per_component.push((labels[v], 1)),
            }
        }
        let joined: usize = per_component.iter().map(|&(_, c)| c * (c - 1) / 2).sum();
        (per_component.len() == 1, joined as f64 / (k * (k - 1) / 2) as f64)
    }
}

/// Calls `visit(u, v)` once for every unordered pair of `members` (indices into `points`,
/// all finite) that lie in the same or adjacent cells of a grid of side a hair over `reach`:
/// a superset of the pairs within `reach` of each other along both axes. The caller applies
/// its exact test. Used by the graph and by the oracle's box graph.
pub(crate) fn near_pairs(points: &[Point], members: &[u32], reach: f64, mut visit: impl FnMut(usize, usize)) {
    if members.is_empty() {
        return;
    }
    // Cells a hair wider than the reach: two points within reach differ by less than one cell
    // along each axis even after rounding, so they lie in the same or adjacent cells.
    let cell = reach * (1.0 + 1e-9);
    let (mut lo_x, mut lo_y) = (f64::INFINITY, f64::INFINITY);
    for &v in members {
        lo_x = lo_x.min(points[v as usize].x);
        lo_y = lo_y.min(points[v as usize].y);
    }
    let key = |p: Point| (((p.x - lo_x) / cell).floor() as i64, ((p.y - lo_y) / cell).floor() as i64);
    // (cell x, cell y, point), sorted by cell then point.
    let mut cells: Vec<(i64, i64, u32)> = members
        .iter()
        .map(|&v| {
            let (cx, cy) = key(points[v as usize]);
            (cx, cy, v)
        })
        .collect();
    cells.sort_unstable();
    let run = |cx: i64, cy: i64| {
        let start = cells.partition_point(|&(x, y, _)| (x, y) < (cx, cy));
        let end = start + cells[start..].partition_point(|&(x, y, _)| (x, y) == (cx, cy));
        start..end
    };
    let mut start = 0;
    while start < cells.len() {
        let (cx, cy, _) = cells[start];
        let here = run(cx, cy);
        // Each pair of cells once: this cell with itself and with the four neighbours that
        // come after it in (x, y) order.
        for (dx, dy) in [(0i64, 0i64), (0, 1), (1, -1), (1, 0), (1, 1)] {
            let same = (dx, dy) == (0, 0);
            let there = if same { here.clone() } else { run(cx.saturating_add(dx), cy.saturating_add(dy)) };
            for a in here.clone() {
                for b in there.clone() {
                    if !same || b > a {
                        visit(cells[a].2 as usize, cells[b].2 as usize);
                    }
                }
            }
        }
        start = here.end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_iff_within_range_inclusive() {
        let p = [Point::new(0.0, 0.0), Point::new(0.25, 0.0), Point::new(0.5, 0.1)];
        let g = Graph::build(&p, &[], 0.25);
        assert!(g.has_edge(0, 1));
        assert!(!g.has_edge(1, 2));
        assert_eq!(g.largest_component(), 2);
        assert!(!g.connected(0, 2));
    }

    #[test]
    fn pairs_of_targets_are_counted_by_component() {
        // Targets 0, 1, 2 joined; target 3 alone: 3 of 6 pairs.
        let p = [Point::new(0.0, 0.0), Point::new(0.2, 0.0), Point::new(0.4, 0.0), Point::new(0.9, 0.9)];
        let g = Graph::build(&p, &[], 0.25);
        assert_eq!(g.targets_joined(0, 4), (false, 0.5));
        assert_eq!(g.targets_joined(0, 3), (true, 1.0));
        assert_eq!(g.targets_joined(2, 2), (false, 0.0));
    }

    #[test]
    fn the_grid_finds_the_edges_of_nodes_in_adjacent_cells_and_exactly_at_the_range() {
        let mut p: Vec<Point> = (0..40).map(|i| Point::new(0.25 * (i % 5) as f64, 0.25 * (i / 5) as f64 * 0.5)).collect();
        p.push(Point::new(f64::NAN, 0.5));
        let g = Graph::build(&p, &[], 0.25);
        assert_eq!(g, Graph::build_brute_force(&p, &[], 0.25));
        assert!(g.has_edge(0, 1) && g.neighbors(40).is_empty());
    }

    #[test]
    fn inactive_node_breaks_the_chain() {
        let p = [Point::new(0.0, 0.0), Point::new(0.2, 0.0), Point::new(0.4, 0.0)];
        let g = Graph::build(&p, &[true, true, true], 0.25);
        assert_eq!(g.shortest_path(0, 2), Some(vec![0, 1, 2]));
        let g = Graph::build(&p, &[true, false, true], 0.25);
        assert_eq!(g.shortest_path(0, 2), None);
        assert_eq!(g.largest_component(), 1);
    }
}
