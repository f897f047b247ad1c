//! `jointsom-core`: quaternion self-organizing maps that learn the range of
//! motion of an anatomical joint (Jenkins & Dacey), with the rotation math
//! and exact constraints they are measured against.
//!
//! Quaternions are stored **scalar-last** `(x, y, z, w)`, use the Hamilton
//! product and rotate actively; see [`quat`] for the full statement.
//!
//! The main types are re-exported here; the modules:
//!
//! * [`quat`]: [`Quat`], [`Vec3`] and rotation helpers; [`hull`]: nearest
//!   points of convex hulls in 3-D.
//! * [`lattice`]: the shape of a map and its lattice distances.
//! * [`som`]: the paper's Kohonen map ([`Som`]), its training protocol
//!   ([`train`]) and queries; its winner-search kernels
//!   ([`som::winner`]) and exact tile index ([`som::tiles`]).
//! * [`constraint`]: the [`Constraint`] and [`SignedDistance`] interface
//!   every joint constraint implements, and Lee's cone.
//! * [`region`]: exact swing regions (cap, ellipse, kidney) and the
//!   swing-twist constraint.
//! * [`fixed`]: thinning repeated samples, and the constraint of a joint
//!   that does not move.
//! * [`learned`]: the constraint learned from samples with a trained map
//!   as its index ([`LearnedConstraint`]).
//! * [`batch`] and [`parallel`]: the same operations over slices, in
//!   parallel, and the thread pool they run on.
//! * [`simd`]: the vector level chosen once per process (`JOINTSOM_SIMD`).
//! * [`skeleton`]: a whole rig's limits read from a skeleton model file
//!   ([`Skeleton`]), answering as Python's `SkeletonConstraint` does.
//! * [`synthetic`]: deterministic synthetic orientations (the spiral cap).
//! * [`error`]: the one error type.

#![warn(missing_docs)]

pub mod batch;
pub mod constraint;
pub mod error;
pub mod fixed;
pub mod hinge;
pub mod hull;
pub mod lattice;
pub mod learned;
pub mod parallel;
pub mod quat;
pub mod region;
pub mod simd;
pub mod skeleton;
pub mod som;
pub mod synthetic;

pub use constraint::{ConeConstraint, Constraint, SignedDistance, BOUNDARY_TOL};
pub use error::{Error, Result};
pub use fixed::StaticConstraint;
pub use hinge::HingeConstraint;
pub use lattice::Lattice;
pub use learned::{LearnedConstraint, LearnedParams};
pub use quat::{Quat, Vec3};
pub use region::{Cap, CapMinusCap, EllipticCap, SwingConstraint, SwingRegion, SwingTwist};
pub use simd::Level;
pub use skeleton::{Skeleton, SkeletonError};
pub use som::{train, Schedule, SignMode, Som, SomParams, Winner};
