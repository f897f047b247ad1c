//! The skeleton document into a [`Skeleton`]: every field checked as
//! Python's loaders check it (`SkeletonConstraint.from_dict`,
//! `LearnedConstraint.from_dict`, `QuaternionSOM.from_dict`,
//! `HingeConstraint.from_dict`), and each limit rebuilt with the same
//! numbers in the same order, so that it answers bit for bit as Python's.
//! Errors name the field by its full path in the document
//! (`joints[3].limit.som.lattice.rows`).

use std::collections::HashMap;

use base64::engine::{DecodePaddingMode, GeneralPurpose, GeneralPurposeConfig};
use base64::Engine;
use serde_json::{Map, Value};

use super::{Joint, Kind, Limit, Skeleton, SkeletonError, Status, FORMAT, SCHEMA_VERSION, UNIT_TOL};
use crate::fixed::StaticConstraint;
use crate::hinge::HingeConstraint;
use crate::lattice::Lattice;
use crate::learned::{LearnedConstraint, LearnedParams, K_MAX};
use crate::quat::Quat;
use crate::som::{SignMode, Som};

/// Python's `base64.b64decode(data, validate=True)`: the standard
/// alphabet, canonical padding, any bits after the last byte.
const BASE64: GeneralPurpose = GeneralPurpose::new(
    &base64::alphabet::STANDARD,
    GeneralPurposeConfig::new().with_decode_padding_mode(DecodePaddingMode::RequireCanonical).with_decode_allow_trailing_bits(true),
);

/// The training-schedule fields of a map's `params`.
const SCHEDULE_FIELDS: [&str; 8] =
    ["lr_initial", "lr_min", "lr_factor", "lr_period", "radius_initial", "radius_min", "radius_factor", "radius_period"];

/// The document being read: its name for errors.
struct Doc<'a> {
    path: &'a str,
}

/// A numeric array: its values (as doubles) and shape.
struct Array {
    values: Vec<f64>,
    shape: Vec<usize>,
}

/// How a packed array's bytes are to be read.
#[derive(Clone, Copy, PartialEq)]
enum Dtype {
    F8,
    U4,
    I8,
}

impl Dtype {
    fn parse(s: &str) -> Option<Dtype> {
        Some(match s {
            "<f8" => Dtype::F8,
            "<u4" => Dtype::U4,
            "<i8" => Dtype::I8,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Dtype::F8 | Dtype::I8 => 8,
            Dtype::U4 => 4,
        }
    }
}

/// A decoded packed array (`{"dtype", "shape", "data"}`).
struct Packed {
    dtype: Dtype,
    shape: Vec<usize>,
    raw: Vec<u8>,
}

impl Packed {
    fn floats(&self) -> Vec<f64> {
        match self.dtype {
            Dtype::F8 => self.raw.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))).collect(),
            Dtype::U4 => self.raw.chunks_exact(4).map(|b| f64::from(u32::from_le_bytes(b.try_into().expect("4 bytes")))).collect(),
            Dtype::I8 => self.raw.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")) as f64).collect(),
        }
    }

    fn ints(&self) -> Option<Vec<i64>> {
        match self.dtype {
            Dtype::F8 => None,
            Dtype::U4 => Some(self.raw.chunks_exact(4).map(|b| i64::from(u32::from_le_bytes(b.try_into().expect("4 bytes")))).collect()),
            Dtype::I8 => Some(self.raw.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes"))).collect()),
        }
    }
}

/// A short rendering of a value for messages.
fn show(v: &Value) -> String {
    if is_packed(v) {
        return "a packed array".to_string();
    }
    let s = v.to_string();
    if s.chars().count() > 80 {
        format!("{}...", s.chars().take(77).collect::<String>())
    } else {
        s
    }
}

fn is_packed(v: &Value) -> bool {
    matches!(v, Value::Object(m) if m.len() == 3 && m.contains_key("dtype") && m.contains_key("shape") && m.contains_key("data"))
}

impl Doc<'_> {
    fn missing(&self, field: impl Into<String>) -> SkeletonError {
        SkeletonError::MissingField { path: self.path.to_string(), field: field.into() }
    }

    fn invalid(&self, field: &str, problem: impl Into<String>) -> SkeletonError {
        SkeletonError::InvalidField { path: self.path.to_string(), field: field.to_string(), problem: problem.into() }
    }

    /// `obj[key]`, or a missing-field error naming `at + key` (also when
    /// `obj` is not an object, as Python's `_field` says).
    fn get<'v>(&self, obj: &'v Value, at: &str, key: &str) -> Result<&'v Value, SkeletonError> {
        obj.as_object().and_then(|m| m.get(key)).ok_or_else(|| self.missing(format!("{at}{key}")))
    }

    fn object<'v>(&self, v: &'v Value, field: &str) -> Result<&'v Map<String, Value>, SkeletonError> {
        match v {
            Value::Object(m) if !is_packed(v) => Ok(m),
            _ => Err(self.invalid(field, format!("is {}; expected an object", show(v)))),
        }
    }

    fn string<'v>(&self, v: &'v Value, field: &str, what: &str) -> Result<&'v str, SkeletonError> {
        v.as_str().ok_or_else(|| self.invalid(field, format!("is {}; expected {what}", show(v))))
    }

    fn boolean(&self, v: &Value, field: &str) -> Result<bool, SkeletonError> {
        v.as_bool().ok_or_else(|| self.invalid(field, format!("is {}; expected true or false", show(v))))
    }

    /// A JSON integer (not a float, not a bool), as Python's `int` check.
    fn int(&self, v: &Value, field: &str, what: &str) -> Result<i64, SkeletonError> {
        match v {
            Value::Number(n) if n.is_i64() => Ok(n.as_i64().expect("is_i64")),
            Value::Number(n) if n.is_u64() => {
                Err(self.invalid(field, format!("is {n}; expected {what} (this reader takes up to 2^63 - 1)")))
            }
            _ => Err(self.invalid(field, format!("is {}; expected {what}", show(v)))),
        }
    }

    /// An integer in `[min, max]` as a `usize`.
    fn count(&self, v: &Value, field: &str, min: i64, max: Option<i64>, what: &str) -> Result<usize, SkeletonError> {
        let i = self.int(v, field, what)?;
        if i < min || max.is_some_and(|m| i > m) {
            return Err(self.invalid(field, format!("is {i}; expected {what}")));
        }
        usize::try_from(i).map_err(|_| self.invalid(field, format!("is {i}; expected {what}")))
    }

    /// Any JSON number (integer or float) as a double.
    fn number(&self, v: &Value, field: &str, what: &str) -> Result<f64, SkeletonError> {
        match v {
            Value::Number(n) => Ok(n.as_f64().expect("a JSON number is a double")),
            _ => Err(self.invalid(field, format!("is {}; expected {what}", show(v)))),
        }
    }

    /// A number in a range, as Python's `check_float` (finite; the bounds
    /// open or closed).
    fn ranged(&self, v: &Value, field: &str, lo: (f64, bool), hi: Option<(f64, bool)>) -> Result<f64, SkeletonError> {
        let interval = format!(
            "{}{}, {}{}",
            if lo.1 { "(" } else { "[" },
            lo.0,
            hi.map_or("inf".to_string(), |h| h.0.to_string()),
            if hi.is_none_or(|h| h.1) { ")" } else { "]" }
        );
        let what = format!("a finite number in {interval}");
        let x = self.number(v, field, &what)?;
        let below = if lo.1 { x <= lo.0 } else { x < lo.0 };
        let above = hi.is_some_and(|(h, open)| if open { x >= h } else { x > h });
        if !x.is_finite() || below || above {
            return Err(self.invalid(field, format!("is {x:?}; expected {what}")));
        }
        Ok(x)
    }

    /// The packed array `v` (checked as Python's `_unpack`), or `None`
    /// when `v` is not one.
    fn packed(&self, v: &Value, field: &str) -> Result<Option<Packed>, SkeletonError> {
        if !is_packed(v) {
            return Ok(None);
        }
        let (dtype, shape, data) = (&v["dtype"], &v["shape"], &v["data"]);
        let parsed_dtype = dtype.as_str().and_then(Dtype::parse);
        let parsed_shape: Option<Vec<usize>> =
            shape.as_array().and_then(|s| s.iter().map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok())).collect());
        let (Some(dt), Some(shape)) = (parsed_dtype, parsed_shape) else {
            return Err(self.invalid(
                field,
                format!(
                    "is a packed array with dtype {} and shape {}; expected dtype one of <f8, <u4, <i8 and a shape of non-negative integers",
                    show(dtype),
                    show(shape)
                ),
            ));
        };
        let raw = data
            .as_str()
            .and_then(|s| BASE64.decode(s).ok())
            .ok_or_else(|| self.invalid(field, "is a packed array whose data is not base64"))?;
        let need = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).and_then(|n| n.checked_mul(dt.size()));
        if need != Some(raw.len()) {
            let need = need.map_or("more than the address space".to_string(), |n| format!("{n} bytes"));
            return Err(self.invalid(
                field,
                format!("is a packed array of shape {shape:?} and dtype {}: it needs {need}, its data has {}", show(dtype), raw.len()),
            ));
        }
        Ok(Some(Packed { dtype: dt, shape, raw }))
    }

    /// Every packed array anywhere in `v` is well formed (Python unpacks
    /// them all, read or not).
    fn check_packed(&self, v: &Value, field: &str) -> Result<(), SkeletonError> {
        if is_packed(v) {
            return self.packed(v, field).map(|_| ());
        }
        match v {
            Value::Object(m) => m.iter().try_for_each(|(k, x)| self.check_packed(x, &format!("{field}.{k}"))),
            Value::Array(a) => a.iter().enumerate().try_for_each(|(i, x)| self.check_packed(x, &format!("{field}[{i}]"))),
            _ => Ok(()),
        }
    }

    /// A rectangular array of finite numbers, packed or as nested lists, of
    /// `shape` (`None`: any length), as Python's `_schema.array`.
    fn floats(&self, v: &Value, field: &str, shape: &[Option<usize>], what: &str) -> Result<Array, SkeletonError> {
        let arr = match self.packed(v, field)? {
            Some(p) => Array { values: p.floats(), shape: p.shape },
            None => {
                let mut values = Vec::new();
                let mut dims = Vec::new();
                if !nested(v, 0, &mut dims, &mut values) {
                    return Err(self.invalid(field, format!("is not a rectangular array of numbers; expected {what}")));
                }
                Array { values, shape: dims }
            }
        };
        if arr.shape.len() != shape.len() || arr.shape.iter().zip(shape).any(|(a, s)| s.is_some_and(|s| s != *a)) {
            return Err(self.invalid(field, format!("has shape {:?}; expected {what}", arr.shape)));
        }
        if arr.values.iter().any(|x| !x.is_finite()) {
            return Err(self.invalid(field, "holds non-finite numbers; expected finite values"));
        }
        Ok(arr)
    }

    /// A 1-D list of integers, packed (`<u4` or `<i8`) or plain.
    fn ints(&self, v: &Value, field: &str, what: &str) -> Result<Vec<i64>, SkeletonError> {
        let bad = || self.invalid(field, format!("is {}; expected {what}", show(v)));
        if let Some(p) = self.packed(v, field)? {
            return if p.shape.len() == 1 { p.ints().ok_or_else(bad) } else { Err(bad()) };
        }
        v.as_array().ok_or_else(bad)?.iter().map(|x| x.as_i64().filter(|_| x.is_i64()).ok_or_else(bad)).collect()
    }

    /// An `(n, 4)` array of unit quaternions (to [`UNIT_TOL`]), `n >= 1`.
    fn samples(&self, v: &Value, field: &str) -> Result<Vec<Quat>, SkeletonError> {
        let a = self.floats(v, field, &[None, Some(4)], "an (n, 4) array of unit quaternions")?;
        if a.shape[0] == 0 {
            return Err(self.invalid(field, "is empty; expected the training orientations"));
        }
        let q: Vec<Quat> = a.values.chunks_exact(4).map(|c| Quat::from_xyzw(c[0], c[1], c[2], c[3])).collect();
        // NumPy's norm of each row: the squares summed in order.
        let norms: Vec<f64> = q.iter().map(|r| (r.x * r.x + r.y * r.y + r.z * r.z + r.w * r.w).sqrt()).collect();
        let worst = norms.iter().enumerate().fold((0, -1.0), |b, (i, n)| if (n - 1.0).abs() > b.1 { (i, (n - 1.0).abs()) } else { b });
        if !norms.iter().all(|n| (n - 1.0).abs() <= UNIT_TOL) {
            return Err(self.invalid(
                field,
                format!("row {} has norm {:?}; expected unit quaternions (|norm - 1| <= {UNIT_TOL:e})", worst.0, norms[worst.0]),
            ));
        }
        Ok(q)
    }

    /// `params.axis`: null, or 3 finite numbers not all zero.
    fn axis(&self, params: &Value, at: &str) -> Result<Option<[f64; 3]>, SkeletonError> {
        let field = format!("{at}params.axis");
        let v = self.get(params, &format!("{at}params."), "axis")?;
        if v.is_null() {
            return Ok(None);
        }
        let a = self.floats(v, &field, &[Some(3)], "3 numbers (the rest axis) or null")?;
        if a.values.iter().all(|&c| c == 0.0) {
            return Err(self.invalid(&field, "is all zeros: expected a non-zero 3-vector (x, y, z)"));
        }
        Ok(Some([a.values[0], a.values[1], a.values[2]]))
    }
}

/// Reads `v` as nested lists of numbers into `values`, recording the
/// shape in `dims`; false when it is ragged or holds anything else.
fn nested(v: &Value, depth: usize, dims: &mut Vec<usize>, values: &mut Vec<f64>) -> bool {
    match v {
        Value::Number(n) => {
            if depth != dims.len() {
                return false;
            }
            values.push(n.as_f64().expect("a JSON number is a double"));
            true
        }
        Value::Array(a) => {
            if depth == dims.len() {
                if !values.is_empty() {
                    return false; // a list where an earlier row had a number
                }
                dims.push(a.len());
            } else if depth > dims.len() || dims[depth] != a.len() {
                return false;
            }
            if a.is_empty() && depth + 1 == dims.len() {
                return true;
            }
            a.iter().all(|x| nested(x, depth + 1, dims, values))
        }
        _ => false,
    }
}

/// The whole document.
pub(super) fn skeleton(doc: &Value, path: &str) -> Result<Skeleton, SkeletonError> {
    let d = Doc { path };
    let format = doc.as_object().and_then(|m| m.get("format"));
    if format.and_then(Value::as_str) != Some(FORMAT) {
        let got = match (doc.as_object(), format) {
            (Some(_), Some(f)) => show(f),
            (Some(_), None) => "absent".to_string(),
            (None, _) => format!("absent (the document is {}, not an object)", show(doc)),
        };
        let hint = if format.and_then(Value::as_str) == Some("jointsom-model") {
            " (a one-joint model: use jointsom check / LearnedConstraint.load)"
        } else {
            ""
        };
        return Err(SkeletonError::Format { path: path.to_string(), got, hint });
    }
    let version = &doc["schema_version"];
    if version.as_u64() != Some(SCHEMA_VERSION) || !version.is_u64() {
        return Err(SkeletonError::SchemaVersion {
            path: path.to_string(),
            got: if version.is_null() { "absent".into() } else { show(version) },
        });
    }
    for key in ["params", "rig", "takes", "joints"] {
        d.get(doc, "", key)?;
    }
    d.object(&doc["params"], "params")?;
    if !doc["takes"].is_array() {
        return Err(d.invalid("takes", format!("is {}; expected a list of the training takes", show(&doc["takes"]))));
    }
    if let Some(order) = doc.get("quaternion_order") {
        if order.as_str() != Some("xyzw") {
            return Err(d.invalid("quaternion_order", format!("is {}; expected \"xyzw\" (scalar-last)", show(order))));
        }
    }
    let (rig_format, rig) = rig_joints(&d, &doc["rig"])?;
    let entries = doc["joints"].as_array().ok_or_else(|| d.invalid("joints", format!("is {}; expected a list", show(&doc["joints"]))))?;
    if entries.len() != rig.len() {
        return Err(d.invalid(
            "joints",
            format!("has {} entries but `rig.joints` {}; expected every joint of `rig` once, in the rig's order", entries.len(), rig.len()),
        ));
    }
    let mut joints = Vec::with_capacity(rig.len());
    for (i, (e, r)) in entries.iter().zip(&rig).enumerate() {
        joints.push(joint(&d, e, i, r)?);
    }
    let index = joints.iter().enumerate().map(|(i, j)| (j.name.clone(), i)).collect::<HashMap<_, _>>();
    if index.len() != joints.len() {
        let mut seen = HashMap::new();
        let dup = joints.iter().enumerate().find(|(i, j)| seen.insert(j.name.as_str(), *i).is_some()).map_or(0, |(i, _)| i);
        return Err(d.invalid(
            &format!("rig.joints[{dup}].name"),
            format!("is {:?}, the name of an earlier joint; expected unique names", joints[dup].name),
        ));
    }
    Ok(Skeleton { rig_format, joints, index })
}

/// One joint of `rig.joints`.
struct RigJoint {
    name: String,
    parent: Option<usize>,
    offset: [f64; 3],
    channels: Vec<String>,
}

/// `rig`: its format and joints (Python's `Rig.from_dict`).
fn rig_joints(d: &Doc, rig: &Value) -> Result<(String, Vec<RigJoint>), SkeletonError> {
    let format = rig.get("format").and_then(Value::as_str).filter(|f| matches!(*f, "bvh" | "deepmimic"));
    let list = rig.get("joints").and_then(Value::as_array);
    let (Some(format), Some(list)) = (format, list) else {
        return Err(d.invalid("rig", "must hold `format` (\"bvh\" or \"deepmimic\") and a `joints` list"));
    };
    let mut out = Vec::with_capacity(list.len());
    for (i, j) in list.iter().enumerate() {
        let at = format!("rig.joints[{i}].");
        let name = d.string(d.get(j, &at, "name")?, &format!("{at}name"), "a string")?.to_string();
        let p = d.get(j, &at, "parent")?;
        let parent = if p.is_null() {
            None
        } else {
            let earlier = if i == 0 {
                "null (the first joint has no parent)".to_string()
            } else {
                format!("an earlier joint's index (0 to {}) or null", i - 1)
            };
            Some(d.count(p, &format!("{at}parent"), 0, Some(i as i64 - 1), &earlier)?)
        };
        let off = d.floats(d.get(j, &at, "offset")?, &format!("{at}offset"), &[Some(3)], "3 finite numbers")?;
        let ch = d.get(j, &at, "channels")?;
        let channels = ch
            .as_array()
            .and_then(|c| c.iter().map(|s| s.as_str().map(str::to_string)).collect::<Option<Vec<_>>>())
            .ok_or_else(|| d.invalid(&format!("{at}channels"), format!("is {}; expected a list of channel names", show(ch))))?;
        let kind = d.get(j, &at, "kind")?;
        if kind.as_str().and_then(Kind::parse).is_none() {
            return Err(d.invalid(&format!("{at}kind"), format!("is {}; expected \"ball\", \"hinge\", \"root\" or \"none\"", show(kind))));
        }
        out.push(RigJoint { name, parent, offset: [off.values[0], off.values[1], off.values[2]], channels });
    }
    Ok((format.to_string(), out))
}

/// Entry `i` of `joints`, for rig joint `r`.
fn joint(d: &Doc, e: &Value, i: usize, r: &RigJoint) -> Result<Joint, SkeletonError> {
    let at = format!("joints[{i}].");
    d.object(e, &format!("joints[{i}]"))?;
    d.check_packed(e, &format!("joints[{i}]"))?;
    let name = d.get(e, &at, "name")?;
    if name.as_str() != Some(r.name.as_str()) {
        return Err(d.invalid(
            &format!("{at}name"),
            format!("is {} but rig.joints[{i}] is {:?}; expected every joint of `rig` once, in the rig's order", show(name), r.name),
        ));
    }
    let s = d.get(e, &at, "status")?;
    let status = s.as_str().and_then(Status::parse).ok_or_else(|| {
        d.invalid(&format!("{at}status"), format!("is {}; expected one of learned, static, root, skipped, excluded", show(s)))
    })?;
    let k = d.get(e, &at, "kind")?;
    let kind = k
        .as_str()
        .and_then(Kind::parse)
        .ok_or_else(|| d.invalid(&format!("{at}kind"), format!("is {}; expected \"ball\", \"hinge\", \"root\" or \"none\"", show(k))))?;
    d.count(d.get(e, &at, "frames")?, &format!("{at}frames"), 0, None, "the number of training frames (an integer >= 0)")?;
    for key in ["margin_deg", "accepts"] {
        if let Some(v) = e.get(key).filter(|v| !v.is_null()) {
            d.number(v, &format!("{at}{key}"), "a number or null")?;
        }
    }
    let (limit, paper) = match status {
        Status::Learned | Status::Static => {
            let model = d.get(e, &at, "model")?;
            let limit = d.get(e, &at, "limit")?;
            let lat = format!("{at}limit.");
            match model.as_str() {
                Some("LearnedConstraint") => learned(d, limit, &lat)?,
                Some("HingeConstraint") => (Limit::Hinge(hinge(d, limit, &lat)?), None),
                _ => {
                    return Err(d.invalid(
                        &format!("{at}model"),
                        format!("is {}; expected \"LearnedConstraint\" or \"HingeConstraint\" (joint {:?})", show(model), r.name),
                    ))
                }
            }
        }
        Status::Root | Status::Skipped | Status::Excluded => (Limit::None, None),
    };
    Ok(Joint { name: r.name.clone(), parent: r.parent, offset: r.offset, channels: r.channels.clone(), kind, status, limit, paper })
}

/// `k`, `reach`, `max_iter`, `margin` and `mode` of a learned model's
/// params, typed as Python's `_query_params` types them (static models
/// have them too, unused: their ranges are checked where they are used).
struct QueryParams {
    k: i64,
    reach: i64,
    max_iter: i64,
    margin: f64,
    paper: bool,
}

fn query_params(d: &Doc, params: &Value, at: &str) -> Result<QueryParams, SkeletonError> {
    let pat = format!("{at}params.");
    let int = |key: &str| d.int(d.get(params, &pat, key)?, &format!("{pat}{key}"), "an integer");
    let (k, reach, max_iter) = (int("k")?, int("reach")?, int("max_iter")?);
    let margin = d.number(d.get(params, &pat, "margin")?, &format!("{pat}margin"), "a number >= 0")?;
    let mode = d.string(d.get(params, &pat, "mode")?, &format!("{pat}mode"), "\"learned\" or \"paper\"")?;
    let paper = match mode {
        "learned" => false,
        "paper" => true,
        _ => return Err(d.invalid(&format!("{pat}mode"), format!("is {mode:?}; expected \"learned\" or \"paper\""))),
    };
    Ok(QueryParams { k, reach, max_iter, margin, paper })
}

impl QueryParams {
    /// The core's parameters, each range checked with its field named.
    fn learned(&self, d: &Doc, at: &str) -> Result<LearnedParams, SkeletonError> {
        let pat = format!("{at}params.");
        let range = |v: i64, key: &str, min: i64, max: Option<i64>, what: &str| {
            if v < min || max.is_some_and(|m| v > m) {
                return Err(d.invalid(&format!("{pat}{key}"), format!("is {v}; expected {what}")));
            }
            usize::try_from(v).map_err(|_| d.invalid(&format!("{pat}{key}"), format!("is {v}; expected {what}")))
        };
        let k = range(self.k, "k", 1, Some(K_MAX as i64), &format!("an integer from 1 to {K_MAX}"))?;
        let reach = range(self.reach, "reach", 0, None, "an integer >= 0")?;
        let max_iter = range(self.max_iter, "max_iter", 1, None, "an integer >= 1")?;
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return Err(d.invalid(&format!("{pat}margin"), format!("is {:?}; expected a finite number >= 0 (units of h)", self.margin)));
        }
        Ok(LearnedParams { k, margin: self.margin, reach, max_iter })
    }
}

/// A `LearnedConstraint` document (`limit`), learned or static.
fn learned(d: &Doc, limit: &Value, at: &str) -> Result<(Limit, Option<SignMode>), SkeletonError> {
    let s = d.get(limit, at, "status")?;
    let status = d.string(s, &format!("{at}status"), "\"learned\" or \"static\"")?;
    let params = d.get(limit, at, "params")?;
    d.object(params, &format!("{at}params"))?;
    let pat = format!("{at}params.");
    for key in ["min_spacing", "static_tol"] {
        d.number(d.get(params, &pat, key)?, &format!("{pat}{key}"), "a number (degrees)")?;
    }
    d.int(d.get(limit, at, "n_input")?, &format!("{at}n_input"), "an integer")?;
    d.number(d.get(limit, at, "spread")?, &format!("{at}spread"), "a number (radians)")?;
    match status {
        "learned" => learned_map(d, limit, params, at),
        "static" => Ok((Limit::Static(static_limit(d, limit, params, at)?), None)),
        _ => Err(d.invalid(&format!("{at}status"), format!("is {status:?}; expected \"learned\" or \"static\""))),
    }
}

/// A learned (not static) `LearnedConstraint`: the map, samples and owners
/// rebuilt into the constraint, its `h` checked against the stored one.
fn learned_map(d: &Doc, limit: &Value, params: &Value, at: &str) -> Result<(Limit, Option<SignMode>), SkeletonError> {
    let som_doc = d.get(limit, at, "som")?;
    d.object(som_doc, &format!("{at}som"))?;
    let (som, sign) = som(d, som_doc, &format!("{at}som."))?;
    let qp = query_params(d, params, at)?;
    let lp = qp.learned(d, at)?;
    d.axis(params, at)?;
    let samples = d.samples(d.get(limit, at, "samples")?, &format!("{at}samples"))?;
    let n_nodes = som.len();
    let owners_field = format!("{at}owners");
    let owners_what = format!("one node index (0 to {}) per sample ({})", n_nodes as i64 - 1, samples.len());
    let owners = d.ints(d.get(limit, at, "owners")?, &owners_field, &owners_what)?;
    if owners.len() != samples.len() || owners.iter().any(|&o| o < 0 || o as u64 >= n_nodes as u64) {
        return Err(d.invalid(&owners_field, format!("must list {owners_what}")));
    }
    let owners: Vec<u32> = owners.iter().map(|&o| o as u32).collect();
    let h = d.number(d.get(limit, at, "h")?, &format!("{at}h"), "a number")?;
    let n = samples.len();
    let c =
        LearnedConstraint::new(som, samples, &owners, lp).map_err(|e| d.invalid(&format!("{at}params"), format!("does not build: {e}")))?;
    let n_input = limit["n_input"].as_i64().expect("checked in learned()");
    if let Some(kept) = limit.get("kept").filter(|k| !k.is_null()) {
        let field = format!("{at}kept");
        let what = format!("which of the {n_input} input rows are the {n} samples, ascending");
        let kept = d.ints(kept, &field, &what)?;
        let ascending = kept.windows(2).all(|w| w[0] < w[1]);
        if kept.len() != n || !ascending || kept.first().is_some_and(|&k| k < 0) || kept.last().is_some_and(|&k| k >= n_input) {
            return Err(d.invalid(&field, format!("must list {what}")));
        }
    }
    // Python's math.isclose(rebuilt, stored, rel_tol=1e-9, abs_tol=1e-15).
    let rebuilt = c.h();
    if !(rebuilt - h).abs().le(&(1e-9 * rebuilt.abs().max(h.abs())).max(1e-15)) {
        return Err(SkeletonError::Tampered { path: d.path.to_string(), field: format!("{at}h"), stored: h, rebuilt });
    }
    Ok((Limit::Learned(c), qp.paper.then_some(sign)))
}

/// The map of a learned model (`som`), as `QuaternionSOM.from_dict`
/// reads and checks it, and its sign mode.
fn som(d: &Doc, doc: &Value, at: &str) -> Result<(Som, SignMode), SkeletonError> {
    let params = d.get(doc, at, "params")?;
    d.object(params, &format!("{at}params"))?;
    let pat = format!("{at}params.");
    let field = |k: &str| format!("{pat}{k}");
    let get = |k: &str| d.get(params, &pat, k);
    // (Each as QuaternionSOM._checked_params bounds it.)
    let unit_open_lo = |k: &str| d.ranged(get(k)?, &field(k), (0.0, true), Some((1.0, false)));
    let below_1e6 = |k: &str| d.ranged(get(k)?, &field(k), (0.0, false), Some((1e6, true)));
    let period = |k: &str| d.count(get(k)?, &field(k), 1, None, "an integer >= 1");
    for k in SCHEDULE_FIELDS {
        match k {
            "lr_initial" | "lr_factor" | "radius_factor" => unit_open_lo(k).map(drop)?,
            "lr_min" => d.ranged(get(k)?, &field(k), (0.0, false), Some((1.0, false))).map(drop)?,
            "radius_initial" | "radius_min" => below_1e6(k).map(drop)?,
            _ => period(k).map(drop)?,
        }
    }
    period("max_epochs")?;
    d.ranged(get("init_range")?, &field("init_range"), (0.0, true), None)?;
    if let Some(tol) = params.get("tol") {
        d.ranged(tol, &field("tol"), (0.0, false), Some((1.0, true)))?;
    }
    let sign = match d.string(get("sign")?, &field("sign"), "\"nearest\" or \"strict\"")? {
        "nearest" => SignMode::Nearest,
        "strict" => SignMode::Strict,
        other => return Err(d.invalid(&field("sign"), format!("is {other:?}; expected \"nearest\" or \"strict\""))),
    };
    d.boolean(get("align_signs")?, &field("align_signs"))?;

    let lattice = d.get(doc, at, "lattice")?;
    d.object(lattice, &format!("{at}lattice"))?;
    let lat = format!("{at}lattice.");
    let side = |k: &str| d.count(d.get(lattice, &lat, k)?, &format!("{lat}{k}"), 1, None, "an integer >= 1");
    let (rows, cols, layers) = (side("rows")?, side("cols")?, side("layers")?);
    let n_nodes = rows.checked_mul(cols).and_then(|n| n.checked_mul(layers));
    let Some(n_nodes) = n_nodes else {
        return Err(d.invalid(&format!("{at}lattice"), format!("is {rows} x {cols} x {layers}: more nodes than the address space")));
    };
    let what = format!("({n_nodes}, 4) for a {rows} x {cols} x {layers} lattice");
    let protos = d.floats(d.get(doc, at, "prototypes")?, &format!("{at}prototypes"), &[Some(n_nodes), Some(4)], &what)?;
    let protos: Vec<Quat> = protos.values.chunks_exact(4).map(|c| Quat::from_xyzw(c[0], c[1], c[2], c[3])).collect();

    let training = d.get(doc, at, "training")?;
    d.object(training, &format!("{at}training"))?;
    let tat = format!("{at}training.");
    for k in ["seed", "n_epochs", "n_train"] {
        d.int(d.get(training, &tat, k)?, &format!("{tat}{k}"), "an integer")?;
    }
    d.boolean(d.get(training, &tat, "converged")?, &format!("{tat}converged"))?;
    d.number(d.get(training, &tat, "fit_seconds")?, &format!("{tat}fit_seconds"), "a number")?;

    let som = Som::from_prototypes(Lattice::cube(rows, cols, layers), &protos)
        .map_err(|e| d.invalid(&format!("{at}prototypes"), format!("does not make a map: {e}")))?;
    Ok((som, sign))
}

/// A static `LearnedConstraint` (`limit.status` `"static"`): its
/// reference rotations and `static_tol`.
fn static_limit(d: &Doc, limit: &Value, params: &Value, at: &str) -> Result<StaticConstraint, SkeletonError> {
    let pat = format!("{at}params.");
    query_params(d, params, at)?;
    d.number(d.get(params, &pat, "tol")?, &format!("{pat}tol"), "a number >= 0")?;
    let shape = d.get(params, &pat, "shape")?;
    let ok = shape.as_array().is_some_and(|s| s.len() == 3 && s.iter().all(|v| v.is_i64()));
    if !ok {
        return Err(d.invalid(&format!("{pat}shape"), format!("is {}; expected [rows, cols, layers]", show(shape))));
    }
    if let Some(seed) = params.get("random_state").filter(|s| !s.is_null()) {
        d.int(seed, &format!("{pat}random_state"), "an integer or null")?;
    }
    d.axis(params, at)?;
    let samples = d.samples(d.get(limit, at, "samples")?, &format!("{at}samples"))?;
    let static_tol = params["static_tol"].as_f64().expect("checked in learned()");
    // numpy.radians: times the double nearest pi / 180.
    let tol = static_tol * (std::f64::consts::PI / 180.0);
    let c = StaticConstraint::new(&samples, tol).map_err(|e| d.invalid(&format!("{pat}static_tol"), format!("is {static_tol:?}: {e}")))?;
    if c.refs().len() != samples.len() {
        return Err(d.invalid(
            &format!("{at}samples"),
            "holds rotations within static_tol / 10 of each other; the file was changed after it was written",
        ));
    }
    Ok(c)
}

/// A `HingeConstraint` document, rebuilt as `HingeConstraint._fitted`
/// builds the core's hinge: the range in degrees widened by the margin
/// (the whole circle when that covers it), converted as `math.radians`.
fn hinge(d: &Doc, limit: &Value, at: &str) -> Result<HingeConstraint, SkeletonError> {
    let s = d.get(limit, at, "status")?;
    if s.as_str() != Some("learned") {
        return Err(d.invalid(&format!("{at}status"), format!("is {}; expected \"learned\"", show(s))));
    }
    let params = d.get(limit, at, "params")?;
    d.object(params, &format!("{at}params"))?;
    let pat = format!("{at}params.");
    let axis_field = format!("{pat}axis");
    let axis = d.floats(d.get(params, &pat, "axis")?, &axis_field, &[Some(3)], "3 numbers (the hinge axis)")?.values;
    let degrees = |obj: &Value, w: &str, k: &str| -> Result<f64, SkeletonError> {
        let x = d.number(d.get(obj, w, k)?, &format!("{w}{k}"), "a number (degrees)")?;
        if !x.is_finite() {
            return Err(d.invalid(&format!("{w}{k}"), format!("is {x:?}; expected a finite number (degrees)")));
        }
        Ok(x)
    };
    let margin = degrees(params, &pat, "margin")?;
    let off_axis_tol = degrees(params, &pat, "off_axis_tol")?;
    let (lo, hi) = (degrees(limit, at, "lo")?, degrees(limit, at, "hi")?);
    degrees(limit, at, "off_axis_max")?;
    d.count(d.get(limit, at, "n_input")?, &format!("{at}n_input"), 1, None, "at least 1 training row")?;
    if !(-360.0 <= lo && lo <= hi && hi <= 360.0 && hi - lo <= 360.0 && (lo + hi).abs() / 2.0 <= 180.0 + 1e-9) {
        return Err(d.invalid(
            &format!("{at}lo"),
            format!(
                "and `{at}hi` are {lo:?} and {hi:?}; expected a range of hinge angles in degrees, lo <= hi <= lo + 360, its middle in (-180, 180]"
            ),
        ));
    }
    if axis.iter().all(|&c| c == 0.0) {
        return Err(d.invalid(&axis_field, "is all zeros: expected a non-zero 3-vector (x, y, z)"));
    }
    if ((axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt() - 1.0).abs() > 1e-9 {
        return Err(d.invalid(&axis_field, format!("is {axis:?}; expected a unit vector (the file stores the normalised axis)")));
    }
    if margin < 0.0 {
        return Err(d.invalid(&format!("{pat}margin"), format!("is {margin:?}; expected a finite number in [0, inf)")));
    }
    if !(0.0..=180.0).contains(&off_axis_tol) {
        return Err(d.invalid(&format!("{pat}off_axis_tol"), format!("is {off_axis_tol:?}; expected a finite number in [0, 180]")));
    }
    let (mut a, mut b) = (lo - margin, hi + margin);
    if b - a >= 360.0 {
        (a, b) = (-180.0, 180.0);
    }
    // math.radians: times the double nearest pi / 180.
    let rad = |x: f64| x * (std::f64::consts::PI / 180.0);
    HingeConstraint::new([axis[0], axis[1], axis[2]], rad(a), rad(b), rad(off_axis_tol))
        .map_err(|e| d.invalid(&format!("{at}lo"), format!("and the margin give no hinge: {e}")))
}
