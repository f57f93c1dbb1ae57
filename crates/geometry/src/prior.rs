//! Derivation of a constraint type's graph prior (thesis 5.4.1; DECISIONS §6).
//!
//! A constraint type is a *grouping* of image points into features (PP: `[y1], [y2]`; PL:
//! `[y1], [y2, y3]`; LL: `[y1, y2], [y3, y4]`). Its graph prior is found by enumerating every
//! connected labelled graph on the points and keeping those that are
//! - *permutation-invariant*: unchanged by every relabelling that keeps the grouping — swapping
//!   the points inside a feature (a line's endpoints) or swapping two features of one type; and
//! - *non-inner-associative*: changed by every *regrouping*, i.e. every relabelling that does
//!   not keep the grouping (such as `[y1, y4], [y3, y2]` for LL), so that the graph still
//!   tells which points belong together.
//!
//! Together the two filters say the graph's automorphism group equals the grouping's
//! symmetry group. Nodes are numbered in grouping order (PL: point 0, line 1-2; LL: line 0-1,
//! line 2-3). The derivation works for any grouping given as data, up to [`MAX_NODES`] nodes.

use crate::constraint::ConstraintKind;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Largest number of nodes the exhaustive derivation accepts (2^21 graphs x 7! relabellings
/// would be too many; 6 nodes is 32768 graphs x 720 relabellings).
pub const MAX_NODES: usize = 6;

/// The kind of image feature a group of nodes forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureKind {
    /// A single point: one node.
    Point,
    /// A line given by two points: two nodes whose order does not matter.
    Line,
}

impl FeatureKind {
    /// Nodes this feature contributes.
    pub fn node_count(self) -> usize {
        match self {
            Self::Point => 1,
            Self::Line => 2,
        }
    }
}

/// A grouping of nodes into features: the data that defines a constraint type's structure.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grouping {
    features: Vec<FeatureKind>,
    /// `feature_of[node]` = index of the feature holding the node.
    feature_of: Vec<usize>,
}

impl Grouping {
    /// A grouping of `features` in order; 2..=[`MAX_NODES`] nodes in all.
    pub fn new(features: Vec<FeatureKind>) -> Result<Self> {
        let feature_of: Vec<usize> = features
            .iter()
            .enumerate()
            .flat_map(|(i, f)| std::iter::repeat_n(i, f.node_count()))
            .collect();
        if feature_of.len() < 2 || feature_of.len() > MAX_NODES {
            return Err(Error::InvalidGrouping {
                reason: format!(
                    "{} nodes; the derivation needs 2 to {MAX_NODES}",
                    feature_of.len()
                ),
            });
        }
        Ok(Self {
            features,
            feature_of,
        })
    }

    /// The grouping of one of the thesis's constraint types.
    pub fn of(kind: ConstraintKind) -> Self {
        use FeatureKind::{Line, Point};
        let features = match kind {
            ConstraintKind::PointToPoint => vec![Point, Point],
            ConstraintKind::PointToLine => vec![Point, Line],
            ConstraintKind::LineToLine => vec![Line, Line],
        };
        let feature_of = features
            .iter()
            .enumerate()
            .flat_map(|(i, f)| std::iter::repeat_n(i, f.node_count()))
            .collect();
        Self {
            features,
            feature_of,
        }
    }

    /// The features, in order.
    pub fn features(&self) -> &[FeatureKind] {
        &self.features
    }

    /// Number of nodes (image points).
    pub fn node_count(&self) -> usize {
        self.feature_of.len()
    }

    /// Whether relabelling nodes by `perm` (node `i` becomes `perm[i]`) keeps the grouping:
    /// every feature's node set maps onto the node set of a feature of the same kind.
    pub fn is_symmetry(&self, perm: &[usize]) -> bool {
        self.features.iter().enumerate().all(|(f, kind)| {
            let image: Vec<usize> = (0..self.node_count())
                .filter(|&n| self.feature_of[n] == f)
                .map(|n| perm[n])
                .collect();
            let target = self.feature_of[image[0]];
            self.features[target] == *kind && image.iter().all(|&n| self.feature_of[n] == target)
        })
    }
}

/// An undirected simple graph on `n` nodes, edges stored as a bit set over node pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Graph {
    n: usize,
    bits: u32,
}

/// Bit position of the pair `i < j` among the `n (n - 1) / 2` pairs.
fn pair_bit(n: usize, i: usize, j: usize) -> usize {
    let (i, j) = if i < j { (i, j) } else { (j, i) };
    i * (2 * n - i - 1) / 2 + (j - i - 1)
}

impl Graph {
    /// A graph from its edge list (`[i, j]`, node numbers below `n`).
    pub fn from_edges(n: usize, edges: &[[usize; 2]]) -> Result<Self> {
        if !(1..=MAX_NODES).contains(&n) {
            return Err(Error::InvalidGrouping {
                reason: format!("graph with {n} nodes"),
            });
        }
        let mut bits = 0;
        for (k, &[i, j]) in edges.iter().enumerate() {
            if i >= n || j >= n || i == j {
                return Err(Error::IndexOutOfRange {
                    what: "graph edge",
                    instance: k,
                    index: i.max(j),
                    len: n,
                });
            }
            bits |= 1 << pair_bit(n, i, j);
        }
        Ok(Self { n, bits })
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.n
    }

    /// The edges as `[i, j]` with `i < j`, in lexicographic order.
    pub fn edges(&self) -> Vec<[usize; 2]> {
        let mut out = Vec::new();
        for i in 0..self.n {
            for j in i + 1..self.n {
                if self.has_edge(i, j) {
                    out.push([i, j]);
                }
            }
        }
        out
    }

    /// Whether `i` and `j` are joined.
    pub fn has_edge(&self, i: usize, j: usize) -> bool {
        i != j && i < self.n && j < self.n && self.bits & (1 << pair_bit(self.n, i, j)) != 0
    }

    /// The graph with node `i` renamed `perm[i]`.
    pub fn relabelled(&self, perm: &[usize]) -> Self {
        let mut bits = 0;
        for [i, j] in self.edges() {
            bits |= 1 << pair_bit(self.n, perm[i], perm[j]);
        }
        Self { n: self.n, bits }
    }

    /// Whether every node is reachable from node 0.
    pub fn is_connected(&self) -> bool {
        let mut seen = 1u32;
        let mut frontier = 1u32;
        while frontier != 0 {
            let mut next = 0;
            for i in (0..self.n).filter(|i| frontier & (1 << i) != 0) {
                for j in 0..self.n {
                    if self.has_edge(i, j) && seen & (1 << j) == 0 {
                        next |= 1 << j;
                    }
                }
            }
            seen |= next;
            frontier = next;
        }
        seen.count_ones() as usize == self.n
    }
}

/// Every connected labelled graph on `n` nodes, in increasing order of edge bit set
/// (1, 4, 38, 728 graphs for n = 2..5).
pub fn connected_graphs(n: usize) -> Result<Vec<Graph>> {
    if !(1..=MAX_NODES).contains(&n) {
        return Err(Error::InvalidGrouping {
            reason: format!("{n} nodes; 1 to {MAX_NODES} supported"),
        });
    }
    let pairs = n * (n - 1) / 2;
    Ok((0..1u32 << pairs)
        .map(|bits| Graph { n, bits })
        .filter(Graph::is_connected)
        .collect())
}

/// All permutations of `0..n` (Heap's algorithm), identity first.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    let mut perm: Vec<usize> = (0..n).collect();
    let mut out = vec![perm.clone()];
    let mut c = vec![0; n];
    let mut i = 1;
    while i < n {
        if c[i] < i {
            if i % 2 == 0 {
                perm.swap(0, i);
            } else {
                perm.swap(c[i], i);
            }
            out.push(perm.clone());
            c[i] += 1;
            i = 1;
        } else {
            c[i] = 0;
            i += 1;
        }
    }
    out
}

/// The outcome of a derivation, with the counts after each filter.
#[derive(Debug, Clone, PartialEq)]
pub struct PriorDerivation {
    /// Connected labelled graphs on the grouping's nodes (the candidates).
    pub candidates: usize,
    /// Candidates that are permutation-invariant.
    pub permutation_invariant: Vec<Graph>,
    /// Of those, the ones that are also non-inner-associative: the prior(s).
    pub selected: Vec<Graph>,
}

/// Runs the derivation for any grouping.
pub fn derive(grouping: &Grouping) -> Result<PriorDerivation> {
    let n = grouping.node_count();
    let candidates = connected_graphs(n)?;
    let (symmetries, regroupings): (Vec<_>, Vec<_>) = permutations(n)
        .into_iter()
        .partition(|p| grouping.is_symmetry(p));
    let permutation_invariant: Vec<Graph> = candidates
        .iter()
        .copied()
        .filter(|g| symmetries.iter().all(|p| g.relabelled(p) == *g))
        .collect();
    let selected = permutation_invariant
        .iter()
        .copied()
        .filter(|g| regroupings.iter().all(|p| g.relabelled(p) != *g))
        .collect();
    Ok(PriorDerivation {
        candidates: candidates.len(),
        permutation_invariant,
        selected,
    })
}

/// The unique graph prior of a grouping; an error if the derivation leaves none or several.
pub fn prior_of(grouping: &Grouping) -> Result<Graph> {
    let d = derive(grouping)?;
    match d.selected.as_slice() {
        [g] => Ok(*g),
        other => Err(Error::InvalidGrouping {
            reason: format!(
                "the derivation leaves {} graphs, not exactly one",
                other.len()
            ),
        }),
    }
}

/// The graph prior of one of the thesis's constraint types (derived, not tabulated).
pub fn prior(kind: ConstraintKind) -> Result<Graph> {
    prior_of(&Grouping::of(kind))
}

#[cfg(test)]
mod tests {
    use super::*;
    use FeatureKind::{Line, Point};

    #[test]
    fn connected_graph_counts() {
        let counts: Vec<usize> = (2..=5)
            .map(|n| connected_graphs(n).unwrap().len())
            .collect();
        assert_eq!(counts, [1, 4, 38, 728]);
    }

    #[test]
    fn permutations_are_all_distinct() {
        let mut p = permutations(4);
        assert_eq!(p.len(), 24);
        p.sort();
        p.dedup();
        assert_eq!(p.len(), 24);
    }

    #[test]
    fn thesis_priors() {
        let pp = derive(&Grouping::of(ConstraintKind::PointToPoint)).unwrap();
        assert_eq!(pp.candidates, 1);
        assert_eq!(
            prior(ConstraintKind::PointToPoint).unwrap().edges(),
            [[0, 1]]
        );

        let pl = derive(&Grouping::of(ConstraintKind::PointToLine)).unwrap();
        assert_eq!(pl.candidates, 4);
        // The V and the triangle are invariant; the triangle is also invariant under regrouping.
        assert_eq!(pl.permutation_invariant.len(), 2);
        assert_eq!(
            prior(ConstraintKind::PointToLine).unwrap().edges(),
            [[0, 1], [0, 2]]
        );

        let ll = derive(&Grouping::of(ConstraintKind::LineToLine)).unwrap();
        assert_eq!(ll.candidates, 38);
        assert_eq!(ll.permutation_invariant.len(), 2, "C4 and K4");
        assert_eq!(ll.selected.len(), 1);
        assert_eq!(
            prior(ConstraintKind::LineToLine).unwrap().edges(),
            [[0, 2], [0, 3], [1, 2], [1, 3]]
        );
    }

    #[test]
    fn works_for_a_new_grouping() {
        // Point-to-point-to-point (three points of one type): only the complete graph is
        // invariant, and no regrouping exists, so the triangle is the prior.
        let ppp = Grouping::new(vec![Point, Point, Point]).unwrap();
        assert_eq!(prior_of(&ppp).unwrap().edges(), [[0, 1], [0, 2], [1, 2]]);
        // Two points and a line: C4 (points joined to both endpoints) is rejected because a
        // regrouping (its rotation) keeps it; adding the point-point edge or the endpoint
        // edge both survive, so the grouping alone does not fix a unique prior.
        let g = Grouping::new(vec![Point, Point, Line]).unwrap();
        let d = derive(&g).unwrap();
        assert_eq!(d.candidates, 38);
        assert_eq!(d.permutation_invariant.len(), 4);
        let mut sel: Vec<_> = d.selected.iter().map(Graph::edges).collect();
        sel.sort();
        assert_eq!(
            sel,
            [
                vec![[0, 1], [0, 2], [0, 3], [1, 2], [1, 3]],
                vec![[0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
            ]
        );
        assert!(matches!(prior_of(&g), Err(Error::InvalidGrouping { .. })));
        for s in &d.selected {
            for p in permutations(4).iter().filter(|p| g.is_symmetry(p)) {
                assert_eq!(s.relabelled(p), *s);
            }
        }
        assert!(Grouping::new(vec![Point]).is_err());
        assert!(Grouping::new(vec![Line, Line, Line, Point]).is_err());
    }

    #[test]
    fn bad_graphs_are_typed_errors() {
        assert!(Graph::from_edges(3, &[[0, 3]]).is_err());
        assert!(Graph::from_edges(3, &[[1, 1]]).is_err());
        assert!(Graph::from_edges(0, &[]).is_err());
        let g = Graph::from_edges(3, &[[2, 0]]).unwrap();
        assert_eq!(g.edges(), [[0, 2]]);
        assert!(!g.is_connected());
    }
}
