//! `jointsom-core`: quaternion self-organizing maps that learn the range of
//! motion of an anatomical joint (Jenkins & Dacey), with the rotation math
//! and exact constraints they are measured against.
//!
//! Quaternions are stored **scalar-last** `(x, y, z, w)`, use the Hamilton
//! product and rotate actively; see [`quat`] for the full statement.
//!
//! * [`quat`]: [`quat::Quat`], [`quat::Vec3`] and rotation helpers.
//! * [`som`]: the paper's Kohonen map, its training protocol and queries.
//! * [`constraint`]: exact constraints (Lee's cone).
//! * [`batch`]: the same operations over slices, in parallel.
//! * [`fixed`]: thinning repeated samples, and the constraint of a joint
//!   that does not move.

pub mod batch;
pub mod constraint;
pub mod error;
pub mod fixed;
pub mod hull;
pub mod index;
pub mod kernels;
pub mod learned;
pub mod parallel;
pub mod quat;
pub mod region;
pub mod simd;
pub mod som;
pub mod synthetic;

pub use error::{Error, Result};
