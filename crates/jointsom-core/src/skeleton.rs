//! A whole rig's limits read from a skeleton model file (the JSON that
//! `jointsom fit-skeleton` writes, `docs/model-format.md`), answering the
//! questions Python's `SkeletonConstraint` answers, with the same answers
//! bit for bit: [`Skeleton::is_valid`], [`Skeleton::correct`] and
//! [`Skeleton::signed_distance_deg`], each with a batch form.
//!
//! Quaternions are **scalar-last** `(x, y, z, w)`, each joint's local
//! rotation relative to its parent in the frame the file's
//! `rotation_frame` states (BVH: the joint's rotation channels composed
//! in file order, intrinsic).
//!
//! Every query checks its rotations as Python's `as_quats` does: a row
//! with a NaN or infinite component, or one of four zeros, is an error
//! naming the row (checked before anything is answered); a row whose norm
//! differs from 1 by more than [`UNIT_TOL`] is normalised first (Python
//! also warns); the others are used as given.
//!
//! What a joint answers depends on its [`Status`]:
//!
//! | status | limit | `is_valid` | `correct` | `signed_distance_deg` |
//! | --- | --- | --- | --- | --- |
//! | `Learned` | [`Limit::Learned`] or [`Limit::Hinge`] | the limit's | the limit's | the limit's, degrees |
//! | `Static` | [`Limit::Static`] or [`Limit::Hinge`] | within `static_tol` of a recorded rotation | onto that ball | the limit's, degrees |
//! | `Root`, `Skipped`, `Excluded` | [`Limit::None`] | `true` | the rotation (normalised as above) | `-inf` |
//!
//! (A root joint fitted with `limit_root` has status `Learned`.)

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use thiserror::Error;

use crate::constraint::{Constraint, SignedDistance};
use crate::fixed::StaticConstraint;
use crate::hinge::HingeConstraint;
use crate::learned::LearnedConstraint;
use crate::quat::Quat;
use crate::som::SignMode;

mod read;

/// The `format` field of a skeleton model file.
pub const FORMAT: &str = "jointsom-skeleton";

/// The skeleton file layout this reader reads (`schema_version`).
pub const SCHEMA_VERSION: u64 = 1;

/// Files larger than this are refused before parsing (as Python does).
pub const MAX_BYTES: u64 = 512 * 1024 * 1024;

/// Query rows whose norm differs from 1 by more than this are normalised
/// before they are answered; closer ones are used as given (Python's
/// `jointsom._validation.UNIT_TOL`).
pub const UNIT_TOL: f64 = 1e-6;

/// What went wrong reading a skeleton file or answering a query. Load
/// errors start with the file's path (`skeleton` for
/// [`Skeleton::from_json`]) and name the field.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SkeletonError {
    /// The file could not be read.
    #[error("{path}: cannot read the skeleton file: {message}")]
    Io {
        /// The file.
        path: String,
        /// The system's reason.
        message: String,
    },

    /// The file is larger than [`MAX_BYTES`].
    #[error("{path}: {size} bytes is larger than the {max}-byte limit of a skeleton file")]
    TooLarge {
        /// The file.
        path: String,
        /// Its size in bytes.
        size: u64,
        /// [`MAX_BYTES`].
        max: u64,
    },

    /// The text is not UTF-8 JSON.
    #[error("{path}: not a jointsom skeleton file (not JSON: {message}); expected the file jointsom fit-skeleton writes")]
    NotJson {
        /// The file.
        path: String,
        /// The parser's reason.
        message: String,
    },

    /// The document's `format` is not [`FORMAT`].
    #[error("{path}: field `format` is {got}; expected \"jointsom-skeleton\"{hint}")]
    Format {
        /// The file.
        path: String,
        /// What the field holds.
        got: String,
        /// A hint when it is a one-joint model.
        hint: &'static str,
    },

    /// The document's `schema_version` is not [`SCHEMA_VERSION`].
    #[error("{path}: skeleton schema version {got}; this reader reads version 1")]
    SchemaVersion {
        /// The file.
        path: String,
        /// What the field holds.
        got: String,
    },

    /// A field the document must have is absent.
    #[error("{path}: missing field `{field}`; the file is not a complete skeleton model")]
    MissingField {
        /// The file.
        path: String,
        /// The field (`joints[3].limit.params.k`).
        field: String,
    },

    /// A field holds a value of the wrong type, shape or range.
    #[error("{path}: field `{field}` {problem}")]
    InvalidField {
        /// The file.
        path: String,
        /// The field.
        field: String,
        /// What it holds and what was expected.
        problem: String,
    },

    /// A learned joint's stored `h` is not the rebuilt constraint's.
    #[error(
        "{path}: field `{field}` is {stored:?} but the stored samples give {rebuilt:?}; the samples, owners or map were \
         changed after the file was written"
    )]
    Tampered {
        /// The file.
        path: String,
        /// The field.
        field: String,
        /// The value in the file.
        stored: f64,
        /// The rebuilt constraint's `h`.
        rebuilt: f64,
    },

    /// A joint index at or past [`Skeleton::joint_count`].
    #[error("joint index {index} is out of range: the skeleton has {count} joints (indices from 0)")]
    JointIndex {
        /// The index given.
        index: usize,
        /// The number of joints.
        count: usize,
    },

    /// A query row with a NaN or infinite component.
    #[error(
        "q row {row} is {value:?}: it contains NaN or infinity; expected finite numbers (x, y, z, w). Remove or repair \
         that row ({count} such row(s) in all)"
    )]
    NonFinite {
        /// The first such row.
        row: usize,
        /// Its components, scalar-last.
        value: [f64; 4],
        /// How many rows are non-finite.
        count: usize,
    },

    /// A query row of four zeros.
    #[error("q row {row} is all zeros: a zero-norm quaternion is not a rotation. Remove or repair that row ({count} such row(s) in all)")]
    ZeroNorm {
        /// The first such row.
        row: usize,
        /// How many rows are zero.
        count: usize,
    },

    /// The core refused a query (a `mode: "paper"` joint whose winning
    /// prototype has zero norm).
    #[error("joint {joint:?}: {source}")]
    Core {
        /// The joint's name.
        joint: String,
        /// The core's error.
        source: crate::Error,
    },
}

/// A joint's status in the model (`docs/model-format.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Status {
    /// Limits learned from the takes.
    Learned,
    /// The joint does not move in the takes: valid within `static_tol` of
    /// a recorded rotation.
    Static,
    /// A joint with position channels (the actor's heading): not limited.
    Root,
    /// A joint without rotation channels: not limited.
    Skipped,
    /// Left out of the fit (`--joints` / `--exclude`): not limited.
    Excluded,
}

impl Status {
    /// The name the file uses (`"learned"`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Learned => "learned",
            Status::Static => "static",
            Status::Root => "root",
            Status::Skipped => "skipped",
            Status::Excluded => "excluded",
        }
    }

    fn parse(s: &str) -> Option<Status> {
        Some(match s {
            "learned" => Status::Learned,
            "static" => Status::Static,
            "root" => Status::Root,
            "skipped" => Status::Skipped,
            "excluded" => Status::Excluded,
            _ => return None,
        })
    }
}

/// What kind of rotation a joint has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Any rotation.
    Ball,
    /// One angle about an axis (DeepMimic's knees and elbows).
    Hinge,
    /// Position channels too: the rig's root.
    Root,
    /// No rotation channels.
    None,
}

impl Kind {
    /// The name the file uses (`"ball"`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Ball => "ball",
            Kind::Hinge => "hinge",
            Kind::Root => "root",
            Kind::None => "none",
        }
    }

    fn parse(s: &str) -> Option<Kind> {
        Some(match s {
            "ball" => Kind::Ball,
            "hinge" => Kind::Hinge,
            "root" => Kind::Root,
            "none" => Kind::None,
            _ => return None,
        })
    }
}

/// The limit of one joint, rebuilt from the file as Python rebuilds it.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // one per joint, built once; boxing would only add a pointer chase per query
pub enum Limit {
    /// A learned region (`LearnedConstraint` with `limit.status` `"learned"`).
    Learned(LearnedConstraint),
    /// A joint that does not move (`LearnedConstraint` with `limit.status`
    /// `"static"`): valid within `static_tol` of a recorded rotation.
    Static(StaticConstraint),
    /// A one-angle joint (`HingeConstraint`), learned or static.
    Hinge(HingeConstraint),
    /// No limit: root, skipped and excluded joints.
    None,
}

/// One joint: its place in the rig and its limit.
#[derive(Clone, Debug)]
pub struct Joint {
    name: String,
    parent: Option<usize>,
    offset: [f64; 3],
    channels: Vec<String>,
    kind: Kind,
    status: Status,
    limit: Limit,
    /// `Some(sign)` for a `mode: "paper"` learned model: `correct` returns
    /// the winning prototype (the map's own sign mode), as Python does.
    paper: Option<SignMode>,
}

impl Joint {
    /// The joint's name in the rig.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The index of its parent joint (an earlier one), `None` for a root.
    pub fn parent(&self) -> Option<usize> {
        self.parent
    }

    /// Its offset from the parent, in the parent's frame (the rig's units).
    pub fn offset(&self) -> [f64; 3] {
        self.offset
    }

    /// Its channels in file order (`"Zrotation"`, ...).
    pub fn channels(&self) -> &[String] {
        &self.channels
    }

    /// Its kind as the joint's entry states it (a root fitted with
    /// `limit_root` is `Ball` there).
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// Its status.
    pub fn status(&self) -> Status {
        self.status
    }

    /// Its limit ([`Limit::None`] for root, skipped and excluded joints).
    pub fn limit(&self) -> &Limit {
        &self.limit
    }

    /// Whether `correct` returns the winning prototype of the map (a model
    /// with `mode: "paper"`) rather than the nearest point of the region.
    pub fn corrects_to_prototype(&self) -> bool {
        self.paper.is_some()
    }
}

/// A rig and one limit per joint, read from a skeleton model file.
///
/// `Sync` and `Send`: queries take `&self` and may run from any number of
/// threads at once.
///
/// # Examples
/// ```no_run
/// use jointsom_core::quat::Quat;
/// use jointsom_core::skeleton::Skeleton;
/// let rig = Skeleton::load("skeleton.json").unwrap();
/// let elbow = rig.joint_index("CC_Base_L_Forearm").unwrap();
/// let q = Quat::from_xyzw(0.0, 0.0, 0.7071067811865476, 0.7071067811865476);
/// if !rig.is_valid(elbow, q).unwrap() {
///     let fixed = rig.correct(elbow, q).unwrap();
///     assert!(rig.is_valid(elbow, fixed).unwrap());
/// }
/// ```
#[derive(Clone, Debug)]
pub struct Skeleton {
    rig_format: String,
    joints: Vec<Joint>,
    index: HashMap<String, usize>,
}

impl Skeleton {
    /// Reads the skeleton document `text`; errors call it `skeleton`.
    ///
    /// # Errors
    /// A document that is not a complete skeleton model, with the field
    /// named: every field Python's `SkeletonConstraint.from_dict` checks
    /// is checked here alike.
    pub fn from_json(text: &str) -> Result<Skeleton, SkeletonError> {
        Self::from_json_named(text, "skeleton")
    }

    /// [`Skeleton::from_json`], errors naming the document `name`.
    ///
    /// # Errors
    /// As [`Skeleton::from_json`].
    pub fn from_json_named(text: &str, name: &str) -> Result<Skeleton, SkeletonError> {
        let doc: serde_json::Value =
            serde_json::from_str(text).map_err(|e| SkeletonError::NotJson { path: name.to_string(), message: e.to_string() })?;
        read::skeleton(&doc, name)
    }

    /// Reads the skeleton file at `path`.
    ///
    /// # Errors
    /// A file that cannot be read, is larger than [`MAX_BYTES`] or is not
    /// UTF-8, and everything [`Skeleton::from_json`] refuses.
    pub fn load(path: impl AsRef<Path>) -> Result<Skeleton, SkeletonError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let io = |e: std::io::Error| SkeletonError::Io { path: name.clone(), message: e.to_string() };
        let size = std::fs::metadata(path).map_err(io)?.len();
        if size > MAX_BYTES {
            return Err(SkeletonError::TooLarge { path: name, size, max: MAX_BYTES });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        let text = String::from_utf8(bytes).map_err(|e| SkeletonError::NotJson { path: name.clone(), message: e.to_string() })?;
        Self::from_json_named(&text, &name)
    }

    /// The rig's format: `"bvh"` or `"deepmimic"`.
    pub fn rig_format(&self) -> &str {
        &self.rig_format
    }

    /// The number of joints (of the rig, in file order).
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// Every joint, in the rig's order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Joint `index`, `None` past the end.
    pub fn joint(&self, index: usize) -> Option<&Joint> {
        self.joints.get(index)
    }

    /// The index of the joint called `name` (case-sensitive).
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    fn joint_at(&self, index: usize) -> Result<&Joint, SkeletonError> {
        self.joints.get(index).ok_or(SkeletonError::JointIndex { index, count: self.joints.len() })
    }

    /// Whether `q` (scalar-last) is within joint `joint`'s limit (always
    /// `true` for a joint without one).
    ///
    /// # Errors
    /// A bad joint index, a non-finite or zero `q`.
    pub fn is_valid(&self, joint: usize, q: Quat) -> Result<bool, SkeletonError> {
        let j = self.joint_at(joint)?;
        let q = unit_rows(std::slice::from_ref(&q))?[0];
        Ok(match &j.limit {
            Limit::Learned(c) => c.is_valid(q),
            Limit::Static(c) => c.is_valid(q),
            Limit::Hinge(c) => c.is_valid(q),
            Limit::None => true,
        })
    }

    /// [`Skeleton::is_valid`] of every row (in parallel, on the pool of
    /// [`crate::parallel`]); the same answers row for row.
    ///
    /// # Errors
    /// A bad joint index, or the first non-finite (else zero) row.
    pub fn is_valid_all(&self, joint: usize, qs: &[Quat]) -> Result<Vec<bool>, SkeletonError> {
        let j = self.joint_at(joint)?;
        let qs = unit_rows(qs)?;
        Ok(crate::parallel::install(|| match &j.limit {
            Limit::Learned(c) => c.is_valid_all(&qs),
            Limit::Static(c) => c.is_valid_all(&qs),
            Limit::Hinge(c) => c.is_valid_all(&qs),
            Limit::None => vec![true; qs.len()],
        }))
    }

    /// `q` moved onto joint `joint`'s limit: a valid rotation unchanged,
    /// bit for bit (after the normalisation the module documentation
    /// states); an invalid one corrected by the limit. A joint without a
    /// limit returns `q`.
    ///
    /// # Errors
    /// A bad joint index, a non-finite or zero `q`.
    pub fn correct(&self, joint: usize, q: Quat) -> Result<Quat, SkeletonError> {
        let j = self.joint_at(joint)?;
        let q = unit_rows(std::slice::from_ref(&q))?[0];
        Ok(match &j.limit {
            Limit::Learned(c) => match j.paper {
                Some(sign) => c.som().correct(q, sign).map_err(|e| core_error(j, e))?,
                None => c.correct(q),
            },
            Limit::Static(c) => c.correct(q),
            Limit::Hinge(c) => c.correct(q),
            Limit::None => q,
        })
    }

    /// [`Skeleton::correct`] of every row; the same answers row for row.
    ///
    /// # Errors
    /// As [`Skeleton::is_valid_all`].
    pub fn correct_all(&self, joint: usize, qs: &[Quat]) -> Result<Vec<Quat>, SkeletonError> {
        let j = self.joint_at(joint)?;
        let qs = unit_rows(qs)?;
        crate::parallel::install(|| match &j.limit {
            Limit::Learned(c) => match j.paper {
                Some(sign) => c.som().correct_all(&qs, sign).map_err(|e| core_error(j, e)),
                None => Ok(c.correct_all(&qs)),
            },
            Limit::Static(c) => Ok(c.correct_all(&qs)),
            Limit::Hinge(c) => Ok(c.correct_all(&qs)),
            Limit::None => Ok(qs.into_owned()),
        })
    }

    /// The signed angle from `q` to joint `joint`'s limit boundary, in
    /// degrees: negative inside, positive outside (each limit's own
    /// measure: see [`LearnedConstraint::signed_distance`],
    /// [`StaticConstraint::signed_distance`],
    /// [`HingeConstraint::signed_distance`]); `-inf` for a joint without a
    /// limit (everything is inside it). The limit's radians times `180 /
    /// pi`, as `numpy.degrees` computes it.
    ///
    /// # Errors
    /// A bad joint index, a non-finite or zero `q`.
    pub fn signed_distance_deg(&self, joint: usize, q: Quat) -> Result<f64, SkeletonError> {
        let j = self.joint_at(joint)?;
        let q = unit_rows(std::slice::from_ref(&q))?[0];
        Ok(match &j.limit {
            Limit::Learned(c) => degrees(c.signed_distance(q)),
            Limit::Static(c) => degrees(c.signed_distance(q)),
            Limit::Hinge(c) => degrees(c.signed_distance(q)),
            Limit::None => f64::NEG_INFINITY,
        })
    }

    /// [`Skeleton::signed_distance_deg`] of every row; the same answers row
    /// for row.
    ///
    /// # Errors
    /// As [`Skeleton::is_valid_all`].
    pub fn signed_distance_deg_all(&self, joint: usize, qs: &[Quat]) -> Result<Vec<f64>, SkeletonError> {
        let j = self.joint_at(joint)?;
        let qs = unit_rows(qs)?;
        let mut d = crate::parallel::install(|| match &j.limit {
            Limit::Learned(c) => c.signed_distance_all(&qs),
            Limit::Static(c) => c.signed_distance_all(&qs),
            Limit::Hinge(c) => c.signed_distance_all(&qs),
            Limit::None => vec![f64::NEG_INFINITY; qs.len()],
        });
        d.iter_mut().for_each(|v| *v = degrees(*v));
        Ok(d)
    }
}

fn core_error(j: &Joint, source: crate::Error) -> SkeletonError {
    SkeletonError::Core { joint: j.name.clone(), source }
}

/// Radians to degrees as `numpy.degrees` computes them: times the double
/// nearest `180 / pi` (`-inf` stays `-inf`).
fn degrees(r: f64) -> f64 {
    r * (180.0 / std::f64::consts::PI)
}

/// The rows a query answers, as Python's `as_quats` makes them: the first
/// row with a NaN or infinite component is an error, else the first row
/// of zeros; rows whose norm (`sqrt` of the squares summed in order x, y,
/// z, w, as NumPy sums them) differs from 1 by more than [`UNIT_TOL`] are
/// normalised ([`Quat::try_normalize`], the kernel Python calls), the
/// others kept as they are. Borrows `qs` when no row changes.
///
/// # Errors
/// [`SkeletonError::NonFinite`], [`SkeletonError::ZeroNorm`].
pub fn unit_rows(qs: &[Quat]) -> Result<Cow<'_, [Quat]>, SkeletonError> {
    let scan = crate::batch::scan(qs, UNIT_TOL);
    if let Some(row) = scan.first_non_finite {
        let count = qs.iter().filter(|q| !q.is_finite()).count();
        return Err(SkeletonError::NonFinite { row, value: qs[row].to_array(), count });
    }
    if let Some(row) = scan.first_zero {
        let count = qs.iter().filter(|q| is_zero(q)).count();
        return Err(SkeletonError::ZeroNorm { row, count });
    }
    // The scan counts generously: only rows it may have flagged are
    // measured again, exactly.
    if scan.maybe_non_unit == 0 {
        return Ok(Cow::Borrowed(qs));
    }
    let off = |q: &Quat| !((q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt() - 1.0).abs().le(&UNIT_TOL);
    let mut out = qs.to_vec();
    for q in out.iter_mut().filter(|q| off(q)) {
        *q = q.try_normalize().expect("finite and not zero: checked above");
    }
    Ok(Cow::Owned(out))
}

fn is_zero(q: &Quat) -> bool {
    q.x == 0.0 && q.y == 0.0 && q.z == 0.0 && q.w == 0.0
}
