//! The C API of jointsom: `libjointsom.so` and `libjointsom.a`, declared
//! in `include/jointsom.h` (generated from this file by cbindgen; the
//! overview at the top of the header is in `cbindgen.toml`).
//!
//! A thin layer over [`jointsom_core::skeleton::Skeleton`]: every call
//! checks its pointers and indices, answers through the skeleton's batch
//! methods, catches any panic at the boundary and reports failures as a
//! code plus a message in a thread-local slot ([`jointsom_last_error`]).
//! The library keeps no other state of its own.

#![warn(missing_docs)]

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use jointsom_core::quat::Quat;
use jointsom_core::skeleton::{Kind, Skeleton, SkeletonError, Status};

/// Success.
pub const JOINTSOM_OK: c_int = 0;
/// A required pointer argument was NULL (the skeleton, a name or path, or
/// `q` or the output buffer of a call with `n > 0`).
pub const JOINTSOM_ERROR_NULL: c_int = 1;
/// The joint index is negative or not below `jointsom_joint_count`.
pub const JOINTSOM_ERROR_JOINT: c_int = 2;
/// A row of `q` is not a rotation: it has a NaN or infinite component, or
/// is all zeros. The message names the first such row (0-based; a NaN
/// anywhere is reported before a zero row); nothing was written.
pub const JOINTSOM_ERROR_QUATERNION: c_int = 3;
/// `n` is too large: `n * 4` doubles do not fit in the address space.
pub const JOINTSOM_ERROR_SIZE: c_int = 4;
/// The model cannot answer this query: a joint whose model file says
/// `mode: "paper"` and whose winning map prototype has zero norm.
pub const JOINTSOM_ERROR_MODEL: c_int = 5;
/// An internal error (a bug in jointsom: a Rust panic, caught at the
/// boundary; the host process goes on). Please report the message.
pub const JOINTSOM_ERROR_INTERNAL: c_int = 6;

/// Status `learned`: limits learned from the takes.
pub const JOINTSOM_STATUS_LEARNED: i32 = 0;
/// Status `static`: the joint did not move in the takes; valid within
/// `static_tol` of a recorded rotation.
pub const JOINTSOM_STATUS_STATIC: i32 = 1;
/// Status `root`: a joint with position channels (the actor's heading),
/// not limited.
pub const JOINTSOM_STATUS_ROOT: i32 = 2;
/// Status `skipped`: a joint without rotation channels, not limited.
pub const JOINTSOM_STATUS_SKIPPED: i32 = 3;
/// Status `excluded`: left out of the fit, not limited.
pub const JOINTSOM_STATUS_EXCLUDED: i32 = 4;

/// Kind `ball`: any rotation.
pub const JOINTSOM_KIND_BALL: i32 = 0;
/// Kind `hinge`: one angle about an axis.
pub const JOINTSOM_KIND_HINGE: i32 = 1;
/// Kind `root`: has position channels.
pub const JOINTSOM_KIND_ROOT: i32 = 2;
/// Kind `none`: no rotation channels.
pub const JOINTSOM_KIND_NONE: i32 = 3;

/// A loaded skeleton model: the rig and one limit per joint. Opaque; made
/// by `jointsom_skeleton_load`, released by `jointsom_skeleton_free`.
/// Immutable once loaded: any number of threads may query one at once.
#[allow(non_camel_case_types)] // the C name
pub struct jointsom_skeleton {
    inner: Skeleton,
    /// Joint names as C strings, alive as long as the skeleton.
    names: Vec<CString>,
}

// Queries take `&Skeleton` from any thread: the model must stay both.
const _: () = {
    const fn shareable<T: Sync + Send>() {}
    shareable::<jointsom_skeleton>();
};

thread_local! {
    static LAST_ERROR: RefCell<Option<CString>> = const { RefCell::new(None) };
}

/// A failed call: its code and message.
struct Failure {
    code: c_int,
    message: String,
}

impl Failure {
    fn new(code: c_int, message: impl Into<String>) -> Failure {
        Failure { code, message: message.into() }
    }
}

impl From<SkeletonError> for Failure {
    fn from(e: SkeletonError) -> Failure {
        let code = match e {
            SkeletonError::JointIndex { .. } => JOINTSOM_ERROR_JOINT,
            SkeletonError::NonFinite { .. } | SkeletonError::ZeroNorm { .. } => JOINTSOM_ERROR_QUATERNION,
            SkeletonError::Core { .. } => JOINTSOM_ERROR_MODEL,
            _ => JOINTSOM_ERROR_INTERNAL, // load errors do not come from queries
        };
        Failure::new(code, e.to_string())
    }
}

fn set_error(message: &str) {
    // (A message cannot hold a NUL byte in C: it is escaped.)
    let c = CString::new(message.replace('\0', "\\0")).expect("no NUL left");
    LAST_ERROR.with(|e| *e.borrow_mut() = Some(c));
}

fn clear_error() {
    LAST_ERROR.with(|e| *e.borrow_mut() = None);
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    let what = p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned());
    format!("internal error in jointsom (a bug; please report it with the model file): {}", what.as_deref().unwrap_or("a panic"))
}

/// Runs `f` at the boundary: its value on success (the error slot
/// cleared), else `fail` with the failure's message in the slot; a panic
/// becomes [`JOINTSOM_ERROR_INTERNAL`] (`code` receives the code).
fn boundary<T>(fail: T, code: &mut c_int, f: impl FnOnce() -> Result<T, Failure>) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => {
            clear_error();
            *code = JOINTSOM_OK;
            v
        }
        Ok(Err(e)) => {
            set_error(&e.message);
            *code = e.code;
            fail
        }
        Err(p) => {
            set_error(&panic_message(p.as_ref()));
            *code = JOINTSOM_ERROR_INTERNAL;
            fail
        }
    }
}

/// [`boundary`] for calls that return their code.
fn status_call(f: impl FnOnce() -> Result<(), Failure>) -> c_int {
    let mut code = JOINTSOM_OK;
    boundary((), &mut code, f);
    code
}

/// The skeleton behind `s`.
///
/// # Safety
/// `s` is NULL or a pointer `jointsom_skeleton_load` returned and that was
/// not freed.
unsafe fn skeleton<'a>(s: *const jointsom_skeleton) -> Result<&'a jointsom_skeleton, Failure> {
    // SAFETY: the caller's precondition.
    unsafe { s.as_ref() }
        .ok_or_else(|| Failure::new(JOINTSOM_ERROR_NULL, "the skeleton is NULL; expected a pointer jointsom_skeleton_load returned"))
}

fn joint_index(s: &jointsom_skeleton, joint: i32) -> Result<usize, Failure> {
    let count = s.inner.joint_count();
    usize::try_from(joint).ok().filter(|&j| j < count).ok_or_else(|| {
        Failure::new(
            JOINTSOM_ERROR_JOINT,
            format!("joint index {joint} is out of range: the skeleton has {count} joints (0 to {})", count as i64 - 1),
        )
    })
}

/// The `n` rows at `q`, borrowed when `q` is aligned for doubles (as any
/// `double *` from C is), else copied.
///
/// # Safety
/// `q` is non-NULL and points to `4 * n` readable doubles that nothing
/// writes while the result lives; `4 * n * 8` bytes fit in `isize`.
unsafe fn rows<'a>(q: *const f64, n: usize) -> std::borrow::Cow<'a, [Quat]> {
    if (q as usize).is_multiple_of(std::mem::align_of::<Quat>()) {
        // SAFETY: aligned, 4 * n readable doubles (the precondition); Quat
        // is four f64 in repr(C), x, y, z, w.
        std::borrow::Cow::Borrowed(unsafe { std::slice::from_raw_parts(q.cast::<Quat>(), n) })
    } else {
        // SAFETY: as above, read without the alignment assumption.
        std::borrow::Cow::Owned((0..n).map(|i| unsafe { q.cast::<Quat>().add(i).read_unaligned() }).collect())
    }
}

/// Checks the arguments every query takes: the skeleton, the joint, and
/// for `n > 0` the pointers and the size. `None` for `n == 0`.
///
/// # Safety
/// As [`skeleton`].
unsafe fn query<'a>(
    s: *const jointsom_skeleton,
    joint: i32,
    q: *const f64,
    n: usize,
    out_is_null: bool,
) -> Result<Option<(&'a jointsom_skeleton, usize)>, Failure> {
    // SAFETY: the caller's precondition.
    let s = unsafe { skeleton(s) }?;
    let j = joint_index(s, joint)?;
    if n == 0 {
        return Ok(None);
    }
    if q.is_null() {
        return Err(Failure::new(
            JOINTSOM_ERROR_NULL,
            format!("q is NULL with n = {n}; expected n quaternions (4 * n doubles, x, y, z, w)"),
        ));
    }
    if out_is_null {
        return Err(Failure::new(JOINTSOM_ERROR_NULL, format!("the output buffer is NULL with n = {n}")));
    }
    if n > isize::MAX as usize / std::mem::size_of::<Quat>() {
        return Err(Failure::new(JOINTSOM_ERROR_SIZE, format!("n = {n} quaternions do not fit in memory")));
    }
    Ok(Some((s, j)))
}

/// The version of the library, e.g. `"0.1.0"` (a static string).
#[no_mangle]
pub extern "C" fn jointsom_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// Why the last call on this thread failed, or NULL when it succeeded
/// (every call but `jointsom_version` and this one sets or clears it; each
/// thread has its own). Valid until the next such call on this thread; do
/// not free it.
#[no_mangle]
pub extern "C" fn jointsom_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ref().map_or(std::ptr::null(), |c| c.as_ptr()))
}

/// Loads the skeleton model file at `path` (UTF-8 JSON written by
/// `jointsom fit-skeleton`; format in docs/model-format.md). Every field
/// is checked and every limit rebuilt exactly as Python rebuilds it.
/// Returns NULL on error (a NULL path, a file that cannot be read, is
/// truncated, is not a skeleton model or was changed after it was
/// written), with the reason, naming the field, in `jointsom_last_error`.
///
/// # Safety
/// `path` is NULL or a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn jointsom_skeleton_load(path: *const c_char) -> *mut jointsom_skeleton {
    let mut code = JOINTSOM_OK;
    boundary(std::ptr::null_mut(), &mut code, || {
        if path.is_null() {
            return Err(Failure::new(JOINTSOM_ERROR_NULL, "path is NULL; expected the skeleton file's path"));
        }
        // SAFETY: a NUL-terminated string (the precondition).
        let bytes = unsafe { CStr::from_ptr(path) }.to_bytes();
        #[cfg(unix)]
        let p = std::path::PathBuf::from(<std::ffi::OsStr as std::os::unix::ffi::OsStrExt>::from_bytes(bytes));
        #[cfg(not(unix))]
        let p = std::path::PathBuf::from(String::from_utf8_lossy(bytes).into_owned());
        let inner = Skeleton::load(&p).map_err(|e| Failure::new(JOINTSOM_ERROR_MODEL, e.to_string()))?;
        if i32::try_from(inner.joint_count()).is_err() {
            return Err(Failure::new(
                JOINTSOM_ERROR_MODEL,
                format!("{}: {} joints are more than this API indexes", p.display(), inner.joint_count()),
            ));
        }
        let names = inner
            .joints()
            .iter()
            .map(|j| {
                CString::new(j.name())
                    .map_err(|_| Failure::new(JOINTSOM_ERROR_MODEL, format!("{}: joint name {:?} holds a NUL byte", p.display(), j.name())))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Box::into_raw(Box::new(jointsom_skeleton { inner, names })))
    })
}

/// Releases a skeleton (NULL is fine). No call may use it afterwards; the
/// caller makes sure no other thread is still querying it.
///
/// # Safety
/// `s` is NULL or a pointer `jointsom_skeleton_load` returned, not freed.
#[no_mangle]
pub unsafe extern "C" fn jointsom_skeleton_free(s: *mut jointsom_skeleton) {
    let mut code = JOINTSOM_OK;
    boundary((), &mut code, || {
        if !s.is_null() {
            // SAFETY: from Box::into_raw in jointsom_skeleton_load, freed once (the precondition).
            drop(unsafe { Box::from_raw(s) });
        }
        Ok(())
    });
}

/// The number of joints (the rig's, in file order; joint `i` is entry `i`
/// of the file's `joints`), or -1 when `s` is NULL.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`.
#[no_mangle]
pub unsafe extern "C" fn jointsom_joint_count(s: *const jointsom_skeleton) -> i32 {
    let mut code = JOINTSOM_OK;
    // SAFETY: the caller's precondition; the count fits (checked at load).
    boundary(-1, &mut code, || Ok(unsafe { skeleton(s) }?.inner.joint_count() as i32))
}

/// The index of the joint called `name` (exact, case-sensitive), or -1
/// when there is none (or `s` or `name` is NULL; the reason is in
/// `jointsom_last_error`).
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`; `name` NULL or NUL-terminated.
#[no_mangle]
pub unsafe extern "C" fn jointsom_joint_index(s: *const jointsom_skeleton, name: *const c_char) -> i32 {
    let mut code = JOINTSOM_OK;
    boundary(-1, &mut code, || {
        // SAFETY: the caller's precondition.
        let s = unsafe { skeleton(s) }?;
        if name.is_null() {
            return Err(Failure::new(JOINTSOM_ERROR_NULL, "name is NULL; expected a joint's name"));
        }
        // SAFETY: NUL-terminated (the precondition).
        let name = unsafe { CStr::from_ptr(name) };
        let found = name.to_str().ok().and_then(|n| s.inner.joint_index(n));
        found
            .map(|i| i as i32)
            .ok_or_else(|| Failure::new(JOINTSOM_ERROR_JOINT, format!("no joint named {:?} in the skeleton", name.to_string_lossy())))
    })
}

/// The name of joint `joint`, valid as long as the skeleton; NULL for a
/// NULL `s` or a bad index.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`.
#[no_mangle]
pub unsafe extern "C" fn jointsom_joint_name(s: *const jointsom_skeleton, joint: i32) -> *const c_char {
    let mut code = JOINTSOM_OK;
    boundary(std::ptr::null(), &mut code, || {
        // SAFETY: the caller's precondition.
        let s = unsafe { skeleton(s) }?;
        Ok(s.names[joint_index(s, joint)?].as_ptr())
    })
}

/// The status of joint `joint`: one of the `JOINTSOM_STATUS_*` values, or
/// -1 for a NULL `s` or a bad index.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`.
#[no_mangle]
pub unsafe extern "C" fn jointsom_joint_status(s: *const jointsom_skeleton, joint: i32) -> i32 {
    let mut code = JOINTSOM_OK;
    boundary(-1, &mut code, || {
        // SAFETY: the caller's precondition.
        let s = unsafe { skeleton(s) }?;
        Ok(match s.inner.joints()[joint_index(s, joint)?].status() {
            Status::Learned => JOINTSOM_STATUS_LEARNED,
            Status::Static => JOINTSOM_STATUS_STATIC,
            Status::Root => JOINTSOM_STATUS_ROOT,
            Status::Skipped => JOINTSOM_STATUS_SKIPPED,
            Status::Excluded => JOINTSOM_STATUS_EXCLUDED,
        })
    })
}

/// The kind of joint `joint` as its entry states it: one of the
/// `JOINTSOM_KIND_*` values, or -1 for a NULL `s` or a bad index.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`.
#[no_mangle]
pub unsafe extern "C" fn jointsom_joint_kind(s: *const jointsom_skeleton, joint: i32) -> i32 {
    let mut code = JOINTSOM_OK;
    boundary(-1, &mut code, || {
        // SAFETY: the caller's precondition.
        let s = unsafe { skeleton(s) }?;
        Ok(match s.inner.joints()[joint_index(s, joint)?].kind() {
            Kind::Ball => JOINTSOM_KIND_BALL,
            Kind::Hinge => JOINTSOM_KIND_HINGE,
            Kind::Root => JOINTSOM_KIND_ROOT,
            Kind::None => JOINTSOM_KIND_NONE,
        })
    })
}

/// The index of the parent of joint `joint` (always an earlier joint), -1
/// for a joint without a parent, or -2 for a NULL `s` or a bad index.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`.
#[no_mangle]
pub unsafe extern "C" fn jointsom_joint_parent(s: *const jointsom_skeleton, joint: i32) -> i32 {
    let mut code = JOINTSOM_OK;
    boundary(-2, &mut code, || {
        // SAFETY: the caller's precondition.
        let s = unsafe { skeleton(s) }?;
        Ok(s.inner.joints()[joint_index(s, joint)?].parent().map_or(-1, |p| p as i32))
    })
}

/// Whether each of the `n` rotations `q` (`4 * n` doubles, scalar-last x,
/// y, z, w, the joint's local rotation relative to its parent) is within
/// joint `joint`'s limit: `valid_out[i]` is 1 or 0.
///
/// Learned and static joints: the limit's answer (static: within
/// `static_tol` of a recorded rotation). Root, skipped and excluded
/// joints: always 1. Rows whose norm differs from 1 by more than 1e-6 are
/// normalised first; a NaN, infinite or all-zero row is an error
/// (`JOINTSOM_ERROR_QUATERNION`, nothing written), for every joint.
/// `n == 0` succeeds and writes nothing. Returns `JOINTSOM_OK` or an error
/// code (message in `jointsom_last_error`).
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`; for `n > 0`, `q` points to `4 * n`
/// readable doubles and `valid_out` to `n` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn jointsom_is_valid(s: *const jointsom_skeleton, joint: i32, q: *const f64, n: usize, valid_out: *mut u8) -> c_int {
    status_call(|| {
        // SAFETY: the caller's precondition.
        let Some((s, j)) = (unsafe { query(s, joint, q, n, valid_out.is_null()) })? else { return Ok(()) };
        let valid: Vec<u8> = {
            // SAFETY: 4 * n doubles at q (the precondition), size checked in `query`.
            let qs = unsafe { rows(q, n) };
            if n == 1 {
                vec![u8::from(s.inner.is_valid(j, qs[0])?)]
            } else {
                s.inner.is_valid_all(j, &qs)?.into_iter().map(u8::from).collect()
            }
        };
        // SAFETY: n writable bytes at valid_out; `valid` is a separate buffer of n bytes.
        unsafe { std::ptr::copy_nonoverlapping(valid.as_ptr(), valid_out, n) };
        Ok(())
    })
}

/// The `n` rotations `q` moved onto joint `joint`'s limit, into `q_out`
/// (`4 * n` doubles, scalar-last). `q_out` may be `q` itself: every row is
/// read before any is written.
///
/// A valid rotation comes back unchanged, bit for bit (after the
/// normalisation below); an invalid one is moved to the nearest point of
/// the learned region, on its boundary (a hinge: its angle clamped into
/// the range; static: onto the ball of `static_tol` about the nearest
/// recorded rotation). Root, skipped and excluded joints: `q` unchanged.
/// Rows whose norm differs from 1 by more than 1e-6 are normalised first
/// (and returned normalised); a NaN, infinite or all-zero row is an error
/// (`JOINTSOM_ERROR_QUATERNION`, nothing written). `n == 0` succeeds.
/// Returns `JOINTSOM_OK` or an error code.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`; for `n > 0`, `q` points to `4 * n`
/// readable doubles and `q_out` to `4 * n` writable ones (the same or not
/// overlapping at all).
#[no_mangle]
pub unsafe extern "C" fn jointsom_correct(s: *const jointsom_skeleton, joint: i32, q: *const f64, n: usize, q_out: *mut f64) -> c_int {
    status_call(|| {
        // SAFETY: the caller's precondition.
        let Some((s, j)) = (unsafe { query(s, joint, q, n, q_out.is_null()) })? else { return Ok(()) };
        let fixed: Vec<Quat> = {
            // SAFETY: as in jointsom_is_valid; the rows are only read in this block.
            let qs = unsafe { rows(q, n) };
            if n == 1 {
                vec![s.inner.correct(j, qs[0])?]
            } else {
                s.inner.correct_all(j, &qs)?
            }
        };
        // SAFETY: 4 * n writable doubles at q_out; `fixed` is a separate
        // buffer of as many bytes, and nothing reads q any more (it may be
        // q_out). Copied as bytes: no alignment needed.
        unsafe { std::ptr::copy_nonoverlapping(fixed.as_ptr().cast::<u8>(), q_out.cast::<u8>(), n * std::mem::size_of::<Quat>()) };
        Ok(())
    })
}

/// The signed angle, in degrees, from each of the `n` rotations `q` to
/// joint `joint`'s limit boundary, into `deg_out` (`n` doubles): negative
/// inside, positive outside (learned joints: accurate to about the
/// samples' spacing; static: the angle to the nearest recorded rotation
/// minus `static_tol`; hinge: the angle past the range). Root, skipped and
/// excluded joints: `-INFINITY` (everything is inside). Normalisation and
/// errors as in `jointsom_is_valid`. Returns `JOINTSOM_OK` or an error code.
///
/// # Safety
/// `s` as in `jointsom_skeleton_free`; for `n > 0`, `q` points to `4 * n`
/// readable doubles and `deg_out` to `n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn jointsom_signed_distance(
    s: *const jointsom_skeleton,
    joint: i32,
    q: *const f64,
    n: usize,
    deg_out: *mut f64,
) -> c_int {
    status_call(|| {
        // SAFETY: the caller's precondition.
        let Some((s, j)) = (unsafe { query(s, joint, q, n, deg_out.is_null()) })? else { return Ok(()) };
        let deg: Vec<f64> = {
            // SAFETY: as in jointsom_is_valid.
            let qs = unsafe { rows(q, n) };
            if n == 1 {
                vec![s.inner.signed_distance_deg(j, qs[0])?]
            } else {
                s.inner.signed_distance_deg_all(j, &qs)?
            }
        };
        // SAFETY: n writable doubles at deg_out; `deg` is a separate buffer. Copied as bytes.
        unsafe { std::ptr::copy_nonoverlapping(deg.as_ptr().cast::<u8>(), deg_out.cast::<u8>(), n * std::mem::size_of::<f64>()) };
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn last_error() -> Option<String> {
        let p = jointsom_last_error();
        // SAFETY: a pointer from jointsom_last_error, read before the next call.
        (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    #[test]
    fn a_panic_becomes_an_internal_error_and_the_next_call_works() {
        let code = status_call(|| panic!("the bug {}", 7));
        assert_eq!(code, JOINTSOM_ERROR_INTERNAL);
        let msg = last_error().unwrap();
        assert!(msg.starts_with("internal error in jointsom") && msg.ends_with("the bug 7"), "{msg}");
        let mut code = JOINTSOM_OK;
        assert_eq!(boundary(-1, &mut code, || -> Result<i32, Failure> { panic!("static message") }), -1);
        assert_eq!(code, JOINTSOM_ERROR_INTERNAL);
        assert!(last_error().unwrap().ends_with("static message"));
        assert_eq!(status_call(|| Ok(())), JOINTSOM_OK);
        assert_eq!(last_error(), None);
    }

    #[test]
    fn failures_carry_their_code_and_message() {
        assert_eq!(status_call(|| Err(Failure::new(JOINTSOM_ERROR_SIZE, "too big"))), JOINTSOM_ERROR_SIZE);
        assert_eq!(last_error().as_deref(), Some("too big"));
        // A NUL byte cannot end a C string early.
        assert_eq!(status_call(|| Err(Failure::new(JOINTSOM_ERROR_JOINT, "a\0b"))), JOINTSOM_ERROR_JOINT);
        assert_eq!(last_error().as_deref(), Some("a\\0b"));
    }

    #[test]
    fn query_errors_map_to_their_codes() {
        let code = |e: SkeletonError| Failure::from(e).code;
        assert_eq!(code(SkeletonError::JointIndex { index: 3, count: 2 }), JOINTSOM_ERROR_JOINT);
        assert_eq!(code(SkeletonError::ZeroNorm { row: 0, count: 1 }), JOINTSOM_ERROR_QUATERNION);
        assert_eq!(code(SkeletonError::NonFinite { row: 0, value: [f64::NAN; 4], count: 1 }), JOINTSOM_ERROR_QUATERNION);
        let core = jointsom_core::Error::ZeroNorm { what: "prototype", index: 0 };
        assert_eq!(code(SkeletonError::Core { joint: "a".into(), source: core }), JOINTSOM_ERROR_MODEL);
    }
}
