//! The communication graph `G(t) = (V, E(t))`: an edge between two nodes iff their
//! Euclidean distance is at most the communication range.
//!
//! Node numbering, used across the crate: agents are `0..n`, then T1 is `n`, T2 is `n + 1`.
//! A node marked inactive (a vehicle the controller has lost) has no edges. Adjacency lists
//! are sorted, so every traversal is deterministic.

use crate::geometry::Point;
use std::collections::VecDeque;

#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    adj: Vec<Vec<u32>>,
}

impl Graph {
    /// Builds the disk graph of `positions` at `range`; `active[v] == false` isolates `v`.
    /// `active` may be shorter than `positions`: missing entries count as active.
    pub fn build(positions: &[Point], active: &[bool], range: f64) -> Graph {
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
    fn inactive_node_breaks_the_chain() {
        let p = [Point::new(0.0, 0.0), Point::new(0.2, 0.0), Point::new(0.4, 0.0)];
        let g = Graph::build(&p, &[true, true, true], 0.25);
        assert_eq!(g.shortest_path(0, 2), Some(vec![0, 1, 2]));
        let g = Graph::build(&p, &[true, false, true], 0.25);
        assert_eq!(g.shortest_path(0, 2), None);
        assert_eq!(g.largest_component(), 1);
    }
}
