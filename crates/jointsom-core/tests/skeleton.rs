//! The skeleton model reader against Python: the fixtures in `tests/data`
//! (fitted and answered by Python, `tests/data/make_skeleton_fixtures.py`)
//! must give Python's answers bit for bit; and one test per rule the
//! reader enforces, each naming the field.

use std::path::PathBuf;

use base64::Engine;
use jointsom_core::quat::Quat;
use jointsom_core::skeleton::{unit_rows, Kind, Limit, Skeleton, SkeletonError, Status, MAX_BYTES};
use serde_json::{json, Value};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn fixture_doc(stem: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(data(&format!("{stem}.json"))).unwrap()).unwrap()
}

fn load(doc: &Value) -> Result<Skeleton, SkeletonError> {
    Skeleton::from_json(&doc.to_string())
}

/// The records of a `*.requests.bin` file: (joint, rows).
fn requests(stem: &str) -> Vec<(i32, Vec<Quat>)> {
    let raw = std::fs::read(data(&format!("{stem}.requests.bin"))).unwrap();
    let mut out = Vec::new();
    let mut rest = &raw[..];
    while !rest.is_empty() {
        let joint = i32::from_le_bytes(rest[0..4].try_into().unwrap());
        let n = u32::from_le_bytes(rest[4..8].try_into().unwrap()) as usize;
        let (rows, tail) = rest[8..].split_at(32 * n);
        rest = tail;
        let c = |r: &[u8], i: usize| f64::from_le_bytes(r[8 * i..8 * i + 8].try_into().unwrap());
        out.push((joint, rows.chunks_exact(32).map(|r| Quat::from_xyzw(c(r, 0), c(r, 1), c(r, 2), c(r, 3))).collect()));
    }
    out
}

/// The answers in the layout of `*.answers.bin`: per record, is_valid,
/// signed_distance (degrees) and correct, each an int32 0 and its output.
/// A record of one row is answered by the single-rotation methods (as
/// Python's fixture asks its single path).
fn answers(s: &Skeleton, records: &[(i32, Vec<Quat>)]) -> Vec<u8> {
    let mut out = Vec::new();
    for (joint, q) in records {
        let j = *joint as usize;
        let (valid, dist, fixed) = if q.len() == 1 {
            (vec![s.is_valid(j, q[0]).unwrap()], vec![s.signed_distance_deg(j, q[0]).unwrap()], vec![s.correct(j, q[0]).unwrap()])
        } else {
            (s.is_valid_all(j, q).unwrap(), s.signed_distance_deg_all(j, q).unwrap(), s.correct_all(j, q).unwrap())
        };
        out.extend(0i32.to_le_bytes());
        out.extend(valid.iter().map(|&v| u8::from(v)));
        out.extend(0i32.to_le_bytes());
        out.extend(dist.iter().flat_map(|d| d.to_le_bytes()));
        out.extend(0i32.to_le_bytes());
        out.extend(fixed.iter().flat_map(|q| q.to_array()).flat_map(|c| c.to_le_bytes()));
    }
    out
}

fn first_difference(a: &[u8], b: &[u8]) -> Option<usize> {
    a.iter().zip(b).position(|(x, y)| x != y).or((a.len() != b.len()).then_some(a.len().min(b.len())))
}

#[test]
fn fixtures_answer_as_python_bit_for_bit() {
    for stem in ["skeleton_bvh", "skeleton_deepmimic"] {
        let s = Skeleton::load(data(&format!("{stem}.json"))).unwrap();
        let records = requests(stem);
        assert_eq!(records.len(), 3 * s.joint_count(), "{stem}");
        let want = std::fs::read(data(&format!("{stem}.answers.bin"))).unwrap();
        let got = answers(&s, &records);
        assert_eq!(first_difference(&got, &want), None, "{stem}: answers differ from Python's at byte shown");
    }
}

#[test]
fn fixtures_ask_both_valid_and_invalid_rotations_of_every_limited_joint() {
    // The bit-identity test above means something only if the fixture's
    // queries exercise both branches of every limit.
    for stem in ["skeleton_bvh", "skeleton_deepmimic"] {
        let s = Skeleton::load(data(&format!("{stem}.json"))).unwrap();
        for (joint, q) in requests(stem).iter().filter(|r| r.1.len() > 1) {
            let j = &s.joints()[*joint as usize];
            let valid = s.is_valid_all(*joint as usize, q).unwrap();
            if matches!(j.limit(), Limit::None) {
                assert!(valid.iter().all(|&v| v), "{stem} {}", j.name());
            } else {
                let n = valid.iter().filter(|&&v| v).count();
                assert!(n >= 5 && n + 5 <= valid.len(), "{stem} {}: {n} of {} valid", j.name(), valid.len());
            }
        }
    }
}

#[test]
fn fixture_joints_have_the_rig_statuses_kinds_and_limits() {
    let s = Skeleton::load(data("skeleton_bvh.json")).unwrap();
    assert_eq!(s.rig_format(), "bvh");
    let got: Vec<(&str, Option<usize>, Status, Kind, &str)> = s
        .joints()
        .iter()
        .map(|j| {
            let limit = match j.limit() {
                Limit::Learned(_) => "learned",
                Limit::Static(_) => "static",
                Limit::Hinge(_) => "hinge",
                Limit::None => "none",
            };
            (j.name(), j.parent(), j.status(), j.kind(), limit)
        })
        .collect();
    assert_eq!(
        got,
        [
            ("Hips", None, Status::Root, Kind::Root, "none"),
            ("Spine", Some(0), Status::Learned, Kind::Ball, "learned"),
            ("Neck", Some(1), Status::Static, Kind::Ball, "static"),
            ("Prop", Some(1), Status::Skipped, Kind::None, "none"),
            ("LeftLeg", Some(0), Status::Learned, Kind::Ball, "learned"),
            ("LeftFoot", Some(4), Status::Excluded, Kind::Ball, "none"),
        ]
    );
    assert_eq!(s.joints()[3].channels(), ["Xposition", "Yposition", "Zposition"]);
    assert_eq!(s.joints()[1].offset(), [0.0, 10.0, 0.0]);
    assert_eq!(s.joint_index("LeftLeg"), Some(4));
    assert_eq!(s.joint_index("leftleg"), None);

    let dm = Skeleton::load(data("skeleton_deepmimic.json")).unwrap();
    let knee = dm.joint_index("right_knee").unwrap();
    let still = dm.joint_index("left_knee").unwrap();
    assert!(matches!(dm.joints()[knee].limit(), Limit::Hinge(_)) && dm.joints()[knee].status() == Status::Learned);
    assert!(matches!(dm.joints()[still].limit(), Limit::Hinge(_)) && dm.joints()[still].status() == Status::Static);
    assert_eq!(dm.joints()[knee].kind(), Kind::Hinge);
}

#[test]
fn joints_without_a_limit_accept_everything_unchanged_at_minus_infinity() {
    let s = Skeleton::load(data("skeleton_bvh.json")).unwrap();
    let qs = [Quat::from_xyzw(0.9, -0.1, 0.3, 0.2), Quat::from_xyzw(0.0, 0.0, 0.0, -3.0), Quat::from_xyzw(0.5, 0.5, 0.5, 0.5)];
    for name in ["Hips", "Prop", "LeftFoot"] {
        let j = s.joint_index(name).unwrap();
        assert_eq!(s.is_valid_all(j, &qs).unwrap(), [true; 3]);
        assert_eq!(s.signed_distance_deg_all(j, &qs).unwrap(), [f64::NEG_INFINITY; 3]);
        let fixed = s.correct_all(j, &qs).unwrap();
        // Unit rows unchanged; the row of norm 3 normalised (as Python does).
        assert_eq!(fixed[2], qs[2]);
        assert_eq!(fixed[1], Quat::from_xyzw(0.0, 0.0, 0.0, -1.0));
        let n = qs[0].norm();
        assert_eq!(fixed[0], qs[0].try_normalize().unwrap(), "{name}: norm {n}");
    }
}

#[test]
fn rows_are_normalised_only_beyond_the_unit_tolerance() {
    let q = Quat::from_xyzw(0.0, 0.6, 0.0, 0.8);
    let barely = q.scale(1.0 + 5e-7);
    let off = q.scale(1.0 + 2e-6);
    let rows = [q, barely, off];
    let u = unit_rows(&rows).unwrap();
    assert_eq!(u[0], q);
    assert_eq!(u[1], barely, "within 1e-6 of unit: used as given");
    assert_ne!(u[2], off);
    assert!((u[2].norm() - 1.0).abs() < 1e-15);
    assert!(matches!(unit_rows(&[q, q]).unwrap(), std::borrow::Cow::Borrowed(_)));
}

#[test]
fn non_finite_and_zero_rows_are_errors_naming_the_first_row() {
    let s = Skeleton::load(data("skeleton_bvh.json")).unwrap();
    let good = Quat::IDENTITY;
    let zero = Quat::from_xyzw(0.0, -0.0, 0.0, 0.0);
    let nan = Quat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0);
    let inf = Quat::from_xyzw(0.0, f64::INFINITY, 0.0, 1.0);
    for j in 0..s.joint_count() {
        // A NaN anywhere is reported before a zero row (Python's order).
        let e = s.correct_all(j, &[good, zero, good, nan, inf]).unwrap_err();
        assert!(matches!(e, SkeletonError::NonFinite { row: 3, count: 2, .. }), "{e:?}");
        assert!(e.to_string().contains("q row 3"), "{e}");
        let e = s.is_valid_all(j, &[good, good, zero, zero]).unwrap_err();
        assert_eq!(e, SkeletonError::ZeroNorm { row: 2, count: 2 });
        assert!(e.to_string().contains("q row 2 is all zeros"), "{e}");
        assert!(matches!(s.signed_distance_deg(j, nan), Err(SkeletonError::NonFinite { row: 0, .. })));
        assert!(matches!(s.is_valid(j, zero), Err(SkeletonError::ZeroNorm { row: 0, count: 1 })));
    }
}

#[test]
fn a_joint_index_past_the_end_is_an_error() {
    let s = Skeleton::load(data("skeleton_bvh.json")).unwrap();
    let e = s.is_valid(6, Quat::IDENTITY).unwrap_err();
    assert_eq!(e, SkeletonError::JointIndex { index: 6, count: 6 });
    assert!(e.to_string().contains("joint index 6 is out of range"), "{e}");
    assert!(s.correct_all(99, &[]).is_err());
    assert!(s.joint(6).is_none());
}

#[test]
fn empty_batches_answer_nothing() {
    let s = Skeleton::load(data("skeleton_bvh.json")).unwrap();
    for j in 0..s.joint_count() {
        assert!(s.is_valid_all(j, &[]).unwrap().is_empty());
        assert!(s.correct_all(j, &[]).unwrap().is_empty());
        assert!(s.signed_distance_deg_all(j, &[]).unwrap().is_empty());
    }
}

#[test]
fn threads_querying_one_skeleton_get_the_serial_answers() {
    let s = Skeleton::load(data("skeleton_deepmimic.json")).unwrap();
    let records = requests("skeleton_deepmimic");
    let want = answers(&s, &records);
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4).map(|_| scope.spawn(|| answers(&s, &records))).collect();
        for h in handles {
            assert!(h.join().unwrap() == want);
        }
    });
}

// -- one test per rule of the reader ---------------------------------------------------------

/// A change to a document.
type Edit<'a> = &'a dyn Fn(&mut Value);

fn field_error(doc: &Value) -> (String, String) {
    match load(doc) {
        Err(SkeletonError::InvalidField { field, problem, .. }) => (field, problem),
        other => panic!("expected an invalid-field error, got {other:?}"),
    }
}

fn joint_of<'a>(doc: &'a mut Value, name: &str) -> &'a mut Value {
    let joints = doc["joints"].as_array_mut().unwrap();
    joints.iter_mut().find(|j| j["name"] == name).unwrap()
}

fn packed_f8(values: &[f64], shape: &[usize]) -> Value {
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    json!({"dtype": "<f8", "shape": shape, "data": base64::engine::general_purpose::STANDARD.encode(raw)})
}

#[test]
fn rule_a_file_that_cannot_be_read() {
    let e = Skeleton::load(data("no-such-skeleton.json")).unwrap_err();
    assert!(matches!(&e, SkeletonError::Io { path, .. } if path.ends_with("no-such-skeleton.json")), "{e:?}");
}

#[test]
fn rule_a_file_larger_than_the_limit() {
    let dir = std::env::temp_dir().join(format!("jointsom-skeleton-large-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("huge.json");
    // A sparse file: no disk space used, the size is what is checked.
    std::fs::File::create(&path).unwrap().set_len(MAX_BYTES + 1).unwrap();
    let e = Skeleton::load(&path).unwrap_err();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(matches!(e, SkeletonError::TooLarge { size, .. } if size == MAX_BYTES + 1), "{e:?}");
}

#[test]
fn rule_text_that_is_not_json() {
    let text = std::fs::read_to_string(data("skeleton_bvh.json")).unwrap();
    for bad in [&text[..text.len() / 2], "", "jointsom"] {
        let e = Skeleton::from_json(bad).unwrap_err();
        assert!(matches!(e, SkeletonError::NotJson { .. }), "{e:?}");
        assert!(e.to_string().starts_with("skeleton: not a jointsom skeleton file (not JSON"), "{e}");
    }
    let dir = std::env::temp_dir().join(format!("jointsom-skeleton-latin1-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("s.json"), b"{\"format\": \"jointsom-skeleton\xe9\"}").unwrap();
    let e = Skeleton::load(dir.join("s.json")).unwrap_err();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(matches!(e, SkeletonError::NotJson { .. }), "{e:?}");
}

#[test]
fn rule_the_format_field() {
    let mut doc = fixture_doc("skeleton_bvh");
    doc["format"] = json!("jointsom-model");
    let e = load(&doc).unwrap_err();
    assert!(matches!(&e, SkeletonError::Format { got, .. } if got == "\"jointsom-model\""), "{e:?}");
    assert!(e.to_string().contains("a one-joint model"), "{e}");
    assert!(matches!(load(&json!([1, 2])), Err(SkeletonError::Format { .. })));
    doc.as_object_mut().unwrap().remove("format");
    assert!(matches!(load(&doc), Err(SkeletonError::Format { got, .. }) if got == "absent"));
}

#[test]
fn rule_the_schema_version() {
    let mut doc = fixture_doc("skeleton_bvh");
    for v in [json!(2), json!("1"), json!(null)] {
        doc["schema_version"] = v;
        assert!(matches!(load(&doc), Err(SkeletonError::SchemaVersion { .. })));
    }
}

#[test]
fn rule_missing_fields_are_named() {
    let cases: [(Edit, &str); 6] = [
        (&|d| drop(d.as_object_mut().unwrap().remove("rig")), "rig"),
        (&|d| drop(d.as_object_mut().unwrap().remove("takes")), "takes"),
        (&|d| drop(joint_of(d, "Spine")["limit"].as_object_mut().unwrap().remove("h")), "joints[1].limit.h"),
        (
            &|d| drop(joint_of(d, "Spine")["limit"]["som"]["lattice"].as_object_mut().unwrap().remove("cols")),
            "joints[1].limit.som.lattice.cols",
        ),
        (
            &|d| drop(joint_of(d, "Neck")["limit"]["params"].as_object_mut().unwrap().remove("static_tol")),
            "joints[2].limit.params.static_tol",
        ),
        (&|d| drop(joint_of(d, "Hips").as_object_mut().unwrap().remove("frames")), "joints[0].frames"),
    ];
    for (edit, want) in cases {
        let mut doc = fixture_doc("skeleton_bvh");
        edit(&mut doc);
        let e = load(&doc).unwrap_err();
        assert!(matches!(&e, SkeletonError::MissingField { field, .. } if field == want), "{want}: {e:?}");
        assert!(e.to_string().contains(&format!("missing field `{want}`")), "{e}");
    }
    let mut dm = fixture_doc("skeleton_deepmimic");
    let knee = joint_of(&mut dm, "right_knee");
    knee["limit"].as_object_mut().unwrap().remove("lo");
    assert!(matches!(load(&dm), Err(SkeletonError::MissingField { field, .. }) if field == "joints[4].limit.lo"));
}

#[test]
fn rule_the_rig_must_be_well_formed() {
    let cases: [(Edit, &str); 6] = [
        (&|d| d["rig"]["format"] = json!("fbx"), "rig"),
        (&|d| d["rig"]["joints"][2]["parent"] = json!(2), "rig.joints[2].parent"),
        (&|d| d["rig"]["joints"][0]["parent"] = json!(0), "rig.joints[0].parent"),
        (&|d| d["rig"]["joints"][1]["offset"] = json!([0.0, 1.0]), "rig.joints[1].offset"),
        (&|d| d["rig"]["joints"][1]["channels"] = json!(["Zrotation", 3]), "rig.joints[1].channels"),
        (&|d| d["rig"]["joints"][3]["kind"] = json!("slider"), "rig.joints[3].kind"),
    ];
    for (edit, want) in cases {
        let mut doc = fixture_doc("skeleton_bvh");
        edit(&mut doc);
        assert_eq!(field_error(&doc).0, want);
    }
}

#[test]
fn rule_joints_list_the_rig_in_order() {
    let mut doc = fixture_doc("skeleton_bvh");
    doc["joints"].as_array_mut().unwrap().swap(1, 2);
    let (field, problem) = field_error(&doc);
    assert_eq!(field, "joints[1].name");
    assert!(problem.contains("\"Neck\" but rig.joints[1] is \"Spine\""), "{problem}");
    let mut doc = fixture_doc("skeleton_bvh");
    doc["joints"].as_array_mut().unwrap().pop();
    assert_eq!(field_error(&doc).0, "joints");
    let mut doc = fixture_doc("skeleton_bvh");
    doc["rig"]["joints"][3]["name"] = json!("Spine");
    doc["joints"][3]["name"] = json!("Spine");
    assert_eq!(field_error(&doc).0, "rig.joints[3].name");
}

#[test]
fn rule_status_kind_and_model_are_known_names() {
    let cases: [(Edit, &str); 4] = [
        (&|d| joint_of(d, "Spine")["status"] = json!("frozen"), "joints[1].status"),
        (&|d| joint_of(d, "Spine")["kind"] = json!("slider"), "joints[1].kind"),
        (&|d| joint_of(d, "Spine")["model"] = json!("ConeConstraint"), "joints[1].model"),
        (&|d| joint_of(d, "Spine")["limit"]["status"] = json!("frozen"), "joints[1].limit.status"),
    ];
    for (edit, want) in cases {
        let mut doc = fixture_doc("skeleton_bvh");
        edit(&mut doc);
        assert_eq!(field_error(&doc).0, want);
    }
}

#[test]
fn rule_packed_arrays_are_checked() {
    fn samples(d: &mut Value) -> &mut Value {
        &mut joint_of(d, "Spine")["limit"]["samples"]
    }
    let cases: [(Edit, &str); 5] = [
        (&|d| samples(d)["dtype"] = json!("<f4"), "dtype one of <f8, <u4, <i8"),
        (&|d| samples(d)["shape"] = json!([-1, 4]), "dtype one of <f8, <u4, <i8"),
        (&|d| samples(d)["data"] = json!("not base64!"), "data is not base64"),
        (
            &|d| {
                let s = samples(d)["data"].as_str().unwrap().to_string();
                samples(d)["data"] = json!(&s[..s.len() - 8]);
            },
            "it needs",
        ),
        (&|d| samples(d)["shape"] = json!([4, 4]), "it needs"),
    ];
    for (edit, want) in cases {
        let mut doc = fixture_doc("skeleton_bvh");
        edit(&mut doc);
        let (field, problem) = field_error(&doc);
        assert_eq!(field, "joints[1].limit.samples");
        assert!(problem.contains(want), "{problem}");
    }
    // A packed array anywhere in a joint's entry is checked, read or not.
    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Spine")["limit"]["calibration"]["extra"] = json!({"dtype": "<f8", "shape": [3], "data": "AAAA"});
    assert_eq!(field_error(&doc).0, "joints[1].limit.calibration.extra");
}

#[test]
fn rule_arrays_have_their_shape_and_finite_values() {
    let mut doc = fixture_doc("skeleton_bvh");
    let protos = &mut joint_of(&mut doc, "Spine")["limit"]["som"]["prototypes"];
    protos["shape"] = json!([72, 2]);
    let (field, problem) = field_error(&doc);
    assert_eq!(field, "joints[1].limit.som.prototypes");
    assert!(problem.contains("has shape [72, 2]; expected (36, 4)"), "{problem}");

    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Spine")["limit"]["params"]["axis"] = json!([0.0, 0.0, 0.0]);
    assert_eq!(field_error(&doc).0, "joints[1].limit.params.axis");

    let mut doc = fixture_doc("skeleton_bvh");
    let nan = packed_f8(&[f64::NAN; 16], &[4, 4]);
    joint_of(&mut doc, "Neck")["limit"]["samples"] = nan;
    let (field, problem) = field_error(&doc);
    assert_eq!(field, "joints[2].limit.samples");
    assert!(problem.contains("non-finite"), "{problem}");

    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Neck")["limit"]["samples"] = json!([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0]]);
    assert!(field_error(&doc).1.contains("not a rectangular array"));
}

#[test]
fn rule_samples_are_unit_quaternions() {
    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Neck")["limit"]["samples"] = json!([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.00001]]);
    let (field, problem) = field_error(&doc);
    assert_eq!(field, "joints[2].limit.samples");
    assert!(problem.contains("row 1 has norm 1.00001"), "{problem}");
    joint_of(&mut doc, "Neck")["limit"]["samples"] = json!([]);
    assert!(field_error(&doc).1.contains("expected an (n, 4) array"));
}

#[test]
fn rule_owners_name_a_node_per_sample() {
    let mut doc = fixture_doc("skeleton_bvh");
    let limit = &mut joint_of(&mut doc, "Spine")["limit"];
    let n = limit["samples"]["shape"][0].as_u64().unwrap() as usize;
    let raw: Vec<u8> = (0..n as u32).flat_map(|i| (if i == 7 { 36 } else { i % 36 }).to_le_bytes()).collect();
    limit["owners"] = json!({"dtype": "<u4", "shape": [n], "data": base64::engine::general_purpose::STANDARD.encode(raw)});
    let (field, problem) = field_error(&doc);
    assert_eq!(field, "joints[1].limit.owners");
    assert!(problem.contains("0 to 35"), "{problem}");
    joint_of(&mut doc, "Spine")["limit"]["owners"] = json!([0, 1, 2]);
    assert_eq!(field_error(&doc).0, "joints[1].limit.owners");
    joint_of(&mut doc, "Spine")["limit"]["owners"] = packed_f8(&vec![0.0; n], &[n]);
    assert_eq!(field_error(&doc).0, "joints[1].limit.owners");
}

#[test]
fn rule_kept_lists_input_rows_ascending() {
    let mut doc = fixture_doc("skeleton_bvh");
    let limit = &mut joint_of(&mut doc, "Spine")["limit"];
    let n_input = limit["n_input"].as_i64().unwrap();
    let n = limit["samples"]["shape"][0].as_u64().unwrap() as usize;
    let raw: Vec<u8> = (0..n as u32).rev().flat_map(|i| i.to_le_bytes()).collect();
    limit["kept"] = json!({"dtype": "<u4", "shape": [n], "data": base64::engine::general_purpose::STANDARD.encode(raw)});
    assert_eq!(field_error(&doc).0, "joints[1].limit.kept");
    joint_of(&mut doc, "Spine")["limit"]["n_input"] = json!(n_input);
    joint_of(&mut doc, "Spine")["limit"]["kept"] = json!(null);
    assert!(load(&doc).is_ok(), "kept may be null");
}

#[test]
fn rule_learned_parameters_are_in_range() {
    let cases: [(&str, Value, &str); 7] = [
        ("k", json!(0), "an integer from 1 to 64"),
        ("k", json!(65), "an integer from 1 to 64"),
        ("k", json!(12.0), "an integer"),
        ("reach", json!(-1), "an integer >= 0"),
        ("max_iter", json!(0), "an integer >= 1"),
        ("margin", json!(-0.5), "a finite number >= 0"),
        ("mode", json!("exact"), "\"learned\" or \"paper\""),
    ];
    for (key, value, want) in cases {
        let mut doc = fixture_doc("skeleton_bvh");
        joint_of(&mut doc, "Spine")["limit"]["params"][key] = value;
        let (field, problem) = field_error(&doc);
        assert_eq!(field, format!("joints[1].limit.params.{key}"));
        assert!(problem.contains(want), "{key}: {problem}");
    }
}

#[test]
fn rule_map_parameters_are_in_range() {
    let cases: [(&str, Value); 7] = [
        ("params.lr_initial", json!(0.0)),
        ("params.lr_period", json!(0)),
        ("params.radius_min", json!(1e6)),
        ("params.tol", json!(1.0)),
        ("params.sign", json!("either")),
        ("params.align_signs", json!(1)),
        ("training.converged", json!("yes")),
    ];
    for (path, value) in cases {
        let mut doc = fixture_doc("skeleton_bvh");
        let (group, key) = path.split_once('.').unwrap();
        joint_of(&mut doc, "Spine")["limit"]["som"][group][key] = value;
        assert_eq!(field_error(&doc).0, format!("joints[1].limit.som.{path}"));
    }
    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Spine")["limit"]["som"]["lattice"]["rows"] = json!(0);
    assert_eq!(field_error(&doc).0, "joints[1].limit.som.lattice.rows");
}

#[test]
fn rule_static_joints_keep_their_reference_rotations() {
    let mut doc = fixture_doc("skeleton_bvh");
    let neck = &mut joint_of(&mut doc, "Neck")["limit"];
    // Two references closer than static_tol / 10: not what a fit writes.
    neck["samples"] = json!([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0001, 0.999999995]]);
    let (field, problem) = field_error(&doc);
    assert_eq!(field, "joints[2].limit.samples");
    assert!(problem.contains("within static_tol / 10"), "{problem}");
    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Neck")["limit"]["params"]["static_tol"] = json!(95.0);
    assert_eq!(field_error(&doc).0, "joints[2].limit.params.static_tol");
}

#[test]
fn rule_hinge_fields_are_in_range() {
    let cases: [(&str, Value, &str); 6] = [
        ("lo", json!(10.0), "joints[4].limit.lo"),
        ("hi", json!(400.0), "joints[4].limit.lo"),
        ("n_input", json!(0), "joints[4].limit.n_input"),
        ("params.axis", json!([0.0, 0.0, 2.0]), "joints[4].limit.params.axis"),
        ("params.margin", json!(-1.0), "joints[4].limit.params.margin"),
        ("params.off_axis_tol", json!(181.0), "joints[4].limit.params.off_axis_tol"),
    ];
    for (path, value, want) in cases {
        let mut dm = fixture_doc("skeleton_deepmimic");
        let limit = &mut joint_of(&mut dm, "right_knee")["limit"];
        match path.split_once('.') {
            Some((a, b)) => limit[a][b] = value,
            None => limit[path] = value,
        }
        assert_eq!(field_error(&dm).0, want, "{path}");
    }
    // The stored status of a hinge limit is "learned" even when the joint is static.
    let mut dm = fixture_doc("skeleton_deepmimic");
    joint_of(&mut dm, "left_knee")["limit"]["status"] = json!("static");
    assert_eq!(field_error(&dm).0, "joints[9].limit.status");
}

#[test]
fn rule_the_quaternion_order_is_scalar_last() {
    let mut doc = fixture_doc("skeleton_bvh");
    doc["quaternion_order"] = json!("wxyz");
    assert_eq!(field_error(&doc).0, "quaternion_order");
}

#[test]
fn rule_a_changed_h_is_tampering() {
    let mut doc = fixture_doc("skeleton_bvh");
    let h = joint_of(&mut doc, "LeftLeg")["limit"]["h"].as_f64().unwrap();
    // Within 1e-9 relative is accepted (float text round trips), beyond is not.
    joint_of(&mut doc, "LeftLeg")["limit"]["h"] = json!(h * (1.0 + 5e-10));
    assert!(load(&doc).is_ok());
    joint_of(&mut doc, "LeftLeg")["limit"]["h"] = json!(h * (1.0 + 1e-8));
    let e = load(&doc).unwrap_err();
    assert!(matches!(&e, SkeletonError::Tampered { field, rebuilt, .. } if field == "joints[4].limit.h" && *rebuilt == h), "{e:?}");
    assert!(e.to_string().contains("were changed after the file was written"), "{e}");
}

#[test]
fn paper_mode_corrects_onto_the_winning_prototype() {
    let mut doc = fixture_doc("skeleton_bvh");
    joint_of(&mut doc, "Spine")["limit"]["params"]["mode"] = json!("paper");
    let paper = load(&doc).unwrap();
    let learned = Skeleton::load(data("skeleton_bvh.json")).unwrap();
    let spine = 1;
    assert!(paper.joints()[spine].corrects_to_prototype() && !learned.joints()[spine].corrects_to_prototype());
    let Limit::Learned(c) = paper.joints()[spine].limit() else { panic!("Spine is learned") };
    let q = Quat::from_xyzw(0.7, 0.1, -0.2, 0.5).try_normalize().unwrap();
    let w = c.som().winner(q, jointsom_core::SignMode::Nearest).index as usize;
    assert_eq!(paper.correct(spine, q).unwrap(), c.som().prototype(w).try_normalize().unwrap());
    assert_eq!(paper.correct_all(spine, &[q, q]).unwrap(), [paper.correct(spine, q).unwrap(); 2]);
    // Validity is the learned one either way.
    assert_eq!(paper.is_valid(spine, q).unwrap(), learned.is_valid(spine, q).unwrap());
}

#[test]
fn rule_a_paper_model_whose_winner_has_no_direction() {
    // Every prototype zero except one far from the query: the query's
    // winner is a zero prototype, which has no direction to correct onto.
    let mut doc = fixture_doc("skeleton_bvh");
    let som = &mut joint_of(&mut doc, "Spine")["limit"]["som"];
    let mut p = vec![0.0; 36 * 4];
    p[3] = 1.0;
    som["prototypes"] = packed_f8(&p, &[36, 4]);
    joint_of(&mut doc, "Spine")["limit"]["params"]["mode"] = json!("paper");
    // (The samples' spacing h is measured through the map: store the new one.)
    let Err(SkeletonError::Tampered { rebuilt, .. }) = load(&doc) else { panic!("h depends on the map") };
    joint_of(&mut doc, "Spine")["limit"]["h"] = json!(rebuilt);
    let s = load(&doc).unwrap();
    let q = Quat::from_xyzw(1.0, 0.0, 0.0, 0.0);
    let e = s.correct(1, q).unwrap_err();
    assert!(matches!(&e, SkeletonError::Core { joint, .. } if joint == "Spine"), "{e:?}");
    assert!(matches!(s.correct_all(1, &[q, q]), Err(SkeletonError::Core { .. })));
}
