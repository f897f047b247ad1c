//! The C functions called from Rust, for what C cannot test without
//! undefined behaviour of its own: misaligned buffers, file names that are
//! not UTF-8, joint names with a NUL byte; and the check that
//! include/jointsom.h is what cbindgen makes of src/lib.rs now (build.rs
//! writes that into OUT_DIR). (crates/jointsom-ffi/tests/c/test_abi.c
//! tests the API from C; tests/unit/test_ffi.py compares its answers with
//! Python's.)
//!
//! To update the checked-in header after changing the API or its
//! documentation: `JOINTSOM_BLESS_HEADER=1 cargo test --release -p
//! jointsom-ffi --test abi header`.

use std::ffi::{CStr, CString};
use std::path::PathBuf;

use jointsom::*;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../jointsom-core/tests/data").join(name)
}

fn last_error() -> String {
    let p = jointsom_last_error();
    assert!(!p.is_null(), "an error was set");
    // SAFETY: the slot's string, read before the next call.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

fn load(path: &std::path::Path) -> *mut jointsom_skeleton {
    let c = CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a NUL-terminated path.
    unsafe { jointsom_skeleton_load(c.as_ptr()) }
}

fn rotations(n: usize) -> Vec<f64> {
    let mut s = 0x2545_f491_4f6c_dd1d_u64;
    let mut q: Vec<f64> = (0..4 * n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        })
        .collect();
    for r in q.chunks_exact_mut(4) {
        let norm = r.iter().map(|c| c * c).sum::<f64>().sqrt();
        r.iter_mut().for_each(|c| *c /= norm);
    }
    q
}

#[test]
fn misaligned_buffers_give_the_aligned_answers() {
    let s = load(&fixture("skeleton_bvh.json"));
    assert!(!s.is_null());
    let n = 300;
    let q = rotations(n);
    let mut want = vec![0.0; 4 * n];
    let mut want_deg = vec![0.0; n];
    let mut want_valid = vec![0u8; n];
    // Byte buffers with the doubles at an odd address.
    let mut raw_q = vec![0u8; 32 * n + 1];
    let mut raw_out = vec![0u8; 32 * n + 1];
    raw_q[1..].copy_from_slice(&q.iter().flat_map(|c| c.to_ne_bytes()).collect::<Vec<u8>>());
    let (mq, mout) = (raw_q[1..].as_ptr().cast::<f64>(), raw_out[1..].as_mut_ptr().cast::<f64>());
    for joint in 0..6 {
        // SAFETY: buffers of 4 n (or n) doubles; the misaligned ones are
        // only passed, the library reads and writes them bytewise.
        unsafe {
            assert_eq!(jointsom_correct(s, joint, q.as_ptr(), n, want.as_mut_ptr()), JOINTSOM_OK);
            assert_eq!(jointsom_correct(s, joint, mq, n, mout), JOINTSOM_OK);
            assert_eq!(jointsom_is_valid(s, joint, q.as_ptr(), n, want_valid.as_mut_ptr()), JOINTSOM_OK);
            let mut valid = vec![0u8; n];
            assert_eq!(jointsom_is_valid(s, joint, mq, n, valid.as_mut_ptr()), JOINTSOM_OK);
            assert_eq!(valid, want_valid);
            assert_eq!(jointsom_signed_distance(s, joint, q.as_ptr(), n, want_deg.as_mut_ptr()), JOINTSOM_OK);
            let mut raw_deg = vec![0u8; 8 * n + 1];
            assert_eq!(jointsom_signed_distance(s, joint, mq, n, raw_deg[1..].as_mut_ptr().cast()), JOINTSOM_OK);
            assert_eq!(raw_deg[1..], want_deg.iter().flat_map(|c| c.to_ne_bytes()).collect::<Vec<u8>>()[..]);
            // One row, misaligned.
            assert_eq!(jointsom_correct(s, joint, mq, 1, mout), JOINTSOM_OK);
        }
        let got: Vec<u8> = want.iter().flat_map(|c| c.to_ne_bytes()).collect();
        assert_eq!(raw_out[1..33], got[..32], "joint {joint}");
    }
    // SAFETY: loaded above, freed once.
    unsafe { jointsom_skeleton_free(s) };
}

#[test]
fn correcting_in_place_reads_every_row_first() {
    let s = load(&fixture("skeleton_deepmimic.json"));
    let n = 5000; // large enough for the parallel, reordered batch path
    let q = rotations(n);
    for joint in [1, 4, 9] {
        let mut want = vec![0.0; 4 * n];
        let mut inplace = q.clone();
        // SAFETY: 4 n doubles each; q_out == q is allowed.
        unsafe {
            assert_eq!(jointsom_correct(s, joint, q.as_ptr(), n, want.as_mut_ptr()), JOINTSOM_OK);
            let p = inplace.as_mut_ptr();
            assert_eq!(jointsom_correct(s, joint, p, n, p), JOINTSOM_OK);
        }
        assert!(inplace.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "joint {joint}");
        assert_ne!(want, q, "joint {joint}: some rows were corrected");
    }
    // SAFETY: loaded above, freed once.
    unsafe { jointsom_skeleton_free(s) };
}

#[cfg(unix)]
#[test]
fn a_path_that_is_not_utf8_is_named_in_the_error() {
    use std::os::unix::ffi::OsStrExt;
    let dir = std::env::temp_dir().join(format!("jointsom-ffi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(std::ffi::OsStr::from_bytes(b"skel\xe9ton.json"));
    std::fs::copy(fixture("skeleton_bvh.json"), &path).unwrap();
    let s = load(&path);
    assert!(!s.is_null(), "a Latin-1 file name loads: {}", last_error_or_none());
    // SAFETY: loaded above, freed once.
    unsafe { jointsom_skeleton_free(s) };
    std::fs::remove_file(&path).unwrap();
    assert!(load(&path).is_null());
    assert!(last_error().contains("skel\u{fffd}ton.json"), "{}", last_error());
    std::fs::remove_dir_all(&dir).unwrap();
}

fn last_error_or_none() -> String {
    let p = jointsom_last_error();
    if p.is_null() {
        "no error".into()
    } else {
        last_error()
    }
}

#[test]
fn a_joint_name_with_a_nul_byte_is_refused_at_load() {
    let text = std::fs::read_to_string(fixture("skeleton_bvh.json")).unwrap();
    let text = text.replace("\"Prop\"", "\"Pr\\u0000op\"");
    let path = std::env::temp_dir().join(format!("jointsom-ffi-nul-{}.json", std::process::id()));
    std::fs::write(&path, text).unwrap();
    assert!(load(&path).is_null());
    std::fs::remove_file(&path).unwrap();
    assert!(last_error().contains("holds a NUL byte"), "{}", last_error());
}

#[test]
fn the_version_is_the_crate_version() {
    // SAFETY: a static NUL-terminated string.
    let v = unsafe { CStr::from_ptr(jointsom_version()) };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}

#[test]
fn the_checked_in_header_is_the_generated_one() {
    let generated = std::fs::read_to_string(concat!(env!("OUT_DIR"), "/jointsom.h")).expect("build.rs writes the header");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../include/jointsom.h");
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    if checked_in == generated {
        return;
    }
    if std::env::var_os("JOINTSOM_BLESS_HEADER").is_some() {
        std::fs::write(&path, &generated).expect("include/jointsom.h is writable");
        return;
    }
    let line = checked_in.lines().zip(generated.lines()).position(|(a, b)| a != b).map_or(0, |i| i + 1);
    panic!(
        "include/jointsom.h is stale (first difference near line {line}): regenerate it with \
         `JOINTSOM_BLESS_HEADER=1 cargo test --release -p jointsom-ffi --test abi header` and commit it"
    );
}
