//! The lattice of a map: its shape, node indexing and lattice distances.
//!
//! Shared by the map ([`crate::som`]) and its tile index, neither of which
//! owns it.

use crate::error::{invalid, Result};

/// The shape of the map: `rows x cols x layers` nodes (layers = 1: 2-D).
///
/// Node `(r, c, l)` has index `(l * rows + r) * cols + c`, so a 2-D map is
/// row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lattice {
    /// Nodes per column of a layer.
    pub rows: usize,
    /// Nodes per row (the fastest-varying index).
    pub cols: usize,
    /// Layers (1 for a 2-D map).
    pub layers: usize,
}

impl Lattice {
    /// A 2-D lattice of `rows x cols` nodes.
    pub const fn grid(rows: usize, cols: usize) -> Self {
        Lattice { rows, cols, layers: 1 }
    }

    /// A 3-D lattice.
    pub const fn cube(rows: usize, cols: usize, layers: usize) -> Self {
        Lattice { rows, cols, layers }
    }

    /// The number of nodes.
    pub fn len(&self) -> usize {
        self.rows * self.cols * self.layers
    }

    /// Whether the lattice has no nodes (never true once checked).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The lattice coordinates `(row, col, layer)` of node `i`.
    #[inline]
    pub fn coords(&self, i: usize) -> (usize, usize, usize) {
        let c = i % self.cols;
        let rl = i / self.cols;
        (rl % self.rows, c, rl / self.rows)
    }

    /// The Chebyshev (chessboard) distance between two nodes.
    pub fn chebyshev(&self, a: usize, b: usize) -> usize {
        let (ra, ca, la) = self.coords(a);
        let (rb, cb, lb) = self.coords(b);
        ra.abs_diff(rb).max(ca.abs_diff(cb)).max(la.abs_diff(lb))
    }

    /// Checks that every side is at least 1 and the node count fits `u32`.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming the side.
    pub fn check(&self) -> Result<()> {
        for (name, v) in [("rows", self.rows), ("cols", self.cols), ("layers", self.layers)] {
            if v == 0 {
                return Err(invalid(name, "an integer >= 1", v));
            }
        }
        let n = self.rows.checked_mul(self.cols).and_then(|v| v.checked_mul(self.layers));
        match n {
            Some(n) if n <= u32::MAX as usize => Ok(()),
            _ => Err(invalid(
                "rows * cols * layers",
                format!("at most {} nodes", u32::MAX),
                format!("{} x {} x {}", self.rows, self.cols, self.layers),
            )),
        }
    }
}
