//! The winner search: the hot loop of training and of every query.
//!
//! `argmin_sq_dist` returns the index of the weight vector nearest to `q`
//! (squared Euclidean distance over four component arrays) and that
//! distance, ties going to the lowest index. The reference is plain scalar
//! f64 code computing `((dx*dx + dy*dy) + dz*dz) + dw*dw` with no fused
//! multiply-add. Every other kernel returns bit-identical `(index, distance)`
//! pairs: the choice of kernel changes speed, never answers.
//!
//! * `Avx512`, `Avx2`: the same f64 arithmetic, 8 or 4 lanes at a time.
//! * `Avx512F32`, `Avx2F32` (the default where available): an f32
//!   *screening* pass over f32 copies of the weights ([`Weights32`], 16 or
//!   8 lanes). Every node whose f32 distance is within a rigorous bound `T`
//!   of the smallest f32 distance `m32` is a candidate (see [`screen_slack`]
//!   for the bound); candidates are re-measured with the exact scalar f64
//!   formula and the smallest (lowest index on ties) is the answer.
//!
//!   The screen packs each f32 distance and its node index into one `u32`
//!   key (see `key_threshold` in the source) and keeps, per lane, the two smallest keys
//!   with one-cycle integer min/max. The smallest key names the f32 winner
//!   at once; when no other key lies under the threshold (nearly always,
//!   once a map has spread out) that node is the answer and only its f64
//!   distance is computed. Otherwise the keys (kept on the stack) are
//!   scanned again and all candidates measured in f64, 8 or 4 at a time.
//!   Training is latency-bound (each search waits for the previous
//!   update), so this short dependency chain is what makes the screen pay
//!   off even for 100-node maps.
//!
//!   Queries or weights too large for f32, or a non-finite query, take the
//!   f64 kernel of the same instruction set instead; maps of more than 2^16
//!   nodes (too many for the index bits of a key) take a blocked variant
//!   that stores the f32 distances and scans them against `m32 + T`.

use std::mem::MaybeUninit;

/// Which implementation of the winner search to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// f32 screening (8 lanes) plus exact f64 verification.
    #[cfg(target_arch = "x86_64")]
    Avx2F32,
    /// f32 screening (16 lanes) plus exact f64 verification.
    #[cfg(target_arch = "x86_64")]
    Avx512F32,
}

impl Kernel {
    /// The fastest kernel this CPU supports, unless the environment variable
    /// `JOINTSOM_KERNEL` names another available one (`scalar`, `avx2`,
    /// `avx512`, `avx2-f32`, `avx512-f32`), for measurements. Answers are
    /// the same either way.
    pub fn detect() -> Kernel {
        let available = Kernel::available();
        if let Some(want) = std::env::var_os("JOINTSOM_KERNEL") {
            if let Some(k) = available.iter().find(|k| std::ffi::OsStr::new(k.name()) == want) {
                return *k;
            }
        }
        *available.last().expect("scalar is always available")
    }

    /// Every kernel this CPU can run (for tests that compare them), the
    /// preferred one last.
    pub fn available() -> Vec<Kernel> {
        #[allow(unused_mut)]
        let mut v = vec![Kernel::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                v.push(Kernel::Avx2);
                v.push(Kernel::Avx2F32);
            }
            if is_x86_feature_detected!("avx512f") {
                v.push(Kernel::Avx512);
                v.push(Kernel::Avx512F32);
            }
        }
        v
    }

    /// This kernel if this CPU can run it, else [`Kernel::Scalar`] (the
    /// same answers, bit for bit). Every public kernel function starts
    /// with it: a `Kernel` value can be built by any caller, on any CPU,
    /// and running a vector kernel the CPU lacks would be undefined
    /// behaviour. The detection is cached by the standard library.
    #[inline]
    pub fn runnable(self) -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            let ok = match self {
                Kernel::Scalar => true,
                Kernel::Avx2 | Kernel::Avx2F32 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
                Kernel::Avx512 | Kernel::Avx512F32 => is_x86_feature_detected!("avx512f"),
            };
            if !ok {
                return Kernel::Scalar;
            }
        }
        self
    }

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => "avx512",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2F32 => "avx2-f32",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512F32 => "avx512-f32",
        }
    }
}

/// Component arrays of the weights; all four have the same length.
#[derive(Clone, Copy)]
pub struct Weights<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub z: &'a [f64],
    pub w: &'a [f64],
}

/// f32 copies of [`Weights`] for the screening kernels.
///
/// Contract (the screening kernels rely on it for exactness): each array
/// has the length of the f64 one and holds its values rounded to nearest
/// (`v as f32`), and `max_abs >= |c|` for every *finite* f64 component `c`
/// (infinite padding need not be counted; NaN never wins either way). A
/// `max_abs` above 2^60, infinite or NaN makes the kernels use f64 code.
#[derive(Clone, Copy)]
pub struct Weights32<'a> {
    pub x: &'a [f32],
    pub y: &'a [f32],
    pub z: &'a [f32],
    pub w: &'a [f32],
    pub max_abs: f64,
}

/// One 64-byte cache line, the unit of [`Column`] storage.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct CacheLine([u64; 8]);

/// A column of weights (`f64` or `f32`) on 64-byte aligned storage, so that
/// every SIMD load at a multiple of 64 bytes stays within one cache line
/// (unaligned columns made the screening kernels' timings bimodal).
/// Dereferences to a slice.
#[derive(Clone)]
pub struct Column<T> {
    lines: Vec<CacheLine>,
    len: usize,
    _t: std::marker::PhantomData<T>,
}

impl<T: bytemuck::Pod> Column<T> {
    /// `values`, then `fill` up to `len` (at least `values.len()`).
    pub fn padded(values: impl IntoIterator<Item = T>, len: usize, fill: T) -> Self {
        const { assert!(64 % std::mem::size_of::<T>() == 0 && std::mem::align_of::<T>() <= 64) };
        let per_line = 64 / std::mem::size_of::<T>();
        let mut c = Column { lines: vec![CacheLine([0; 8]); len.div_ceil(per_line)], len, _t: std::marker::PhantomData };
        let mut values = values.into_iter().fuse();
        for slot in c.iter_mut() {
            *slot = values.next().unwrap_or(fill);
        }
        assert!(values.next().is_none(), "more values than the column's length");
        c
    }
}

impl<T: bytemuck::Pod> std::ops::Deref for Column<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: the lines hold at least `len` values of T (size divides
        // 64, alignment at most 64) and any bit pattern is a valid T (Pod).
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr().cast::<T>(), self.len) }
    }
}

impl<T: bytemuck::Pod> std::ops::DerefMut for Column<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as for `deref`, with unique access through `&mut self`.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr().cast::<T>(), self.len) }
    }
}

impl<T: bytemuck::Pod + std::fmt::Debug> std::fmt::Debug for Column<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<T: bytemuck::Pod + PartialEq> PartialEq for Column<T> {
    fn eq(&self, other: &Self) -> bool {
        self[..] == other[..]
    }
}

/// The largest `|component|` of the finite values in `v` (0 for none).
pub fn max_abs_finite(v: &[f64]) -> f64 {
    v.iter().filter(|c| c.is_finite()).fold(0.0f64, |m, c| m.max(c.abs()))
}

/// Index and squared distance of the weight nearest to `q = (qx, qy, qz, qw)`.
/// An empty weight set gives `(0, inf)`. The screening kernels have no f32
/// copies here and run their f64 counterparts; see [`argmin_sq_dist_screened`].
///
/// # Panics
/// If the four arrays differ in length.
#[inline]
pub fn argmin_sq_dist(kernel: Kernel, w: Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    argmin_sq_dist_screened(kernel, w, None, q)
}

/// [`argmin_sq_dist`] with the f32 copies the screening kernels use
/// (ignored by the others). Same answer, bit for bit, for every kernel.
///
/// # Panics
/// If the arrays (f64 and, when given, f32) differ in length.
#[inline]
pub fn argmin_sq_dist_screened(kernel: Kernel, w: Weights<'_>, s: Option<Weights32<'_>>, q: [f64; 4]) -> (usize, f64) {
    let kernel = kernel.runnable();
    let n = w.x.len();
    assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
    if let Some(s) = &s {
        assert!(
            s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n,
            "f32 weight arrays differ in length from the f64 ones"
        );
    }
    match kernel {
        Kernel::Scalar => scalar(w, q, 0, (0, f64::INFINITY)),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `runnable()` above keeps a vector kernel only where this
        // CPU has its features (AVX2 and FMA here).
        Kernel::Avx2 => unsafe { avx2(&w, q) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX-512F.
        Kernel::Avx512 => unsafe { avx512(&w, q) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above; lengths checked just above.
        Kernel::Avx2F32 => match s.and_then(|s| screen_slack(s.max_abs, q).map(|t| (s, t))) {
            Some((s, t)) => unsafe { avx2_f32(&w, &s, q, t) },
            None => unsafe { avx2(&w, q) },
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX-512F.
        Kernel::Avx512F32 => match s.and_then(|s| screen_slack(s.max_abs, q).map(|t| (s, t))) {
            Some((s, t)) => unsafe { avx512_f32::<false>(&w, &s, q, t) },
            None => unsafe { avx512(&w, q) },
        },
    }
}

/// [`argmin_sq_dist_screened`] tuned for maps where many nodes share one
/// weight (training with learning rate 1 copies the pattern into a whole
/// neighbourhood, so the nearest nodes tie exactly): the screen skips the
/// bookkeeping of its single-candidate shortcut, which such maps rarely
/// take. The same answer, bit for bit.
#[inline]
pub fn argmin_sq_dist_screened_ties(kernel: Kernel, w: Weights<'_>, s: Option<Weights32<'_>>, q: [f64; 4]) -> (usize, f64) {
    let kernel = kernel.runnable();
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx512F32 {
        let n = w.x.len();
        assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
        if let Some(s) = s {
            assert!(
                s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n,
                "f32 weight arrays differ in length from the f64 ones"
            );
            let body = n - n % 16;
            if let Some(t) = screen_slack(s.max_abs, q).filter(|_| (16..=SCRATCH_KEYS).contains(&body)) {
                // SAFETY: AVX-512F is present (`runnable()` above); lengths
                // checked above; the keys fit the scratch.
                return unsafe { avx512_f32::<true>(&w, &s, q, t) };
            }
        }
    }
    argmin_sq_dist_screened(kernel, w, s, q)
}

/// Moves a box of nodes towards `x` by `lr`: for each of `rows` runs of
/// `len` nodes starting at `start + r * stride`, and each of the four
/// columns, `w[i] += lr * (x_c - w[i])` (at `lr = 1`, `w[i] = x_c`
/// exactly) and `f[i] = w[i] as f32`; then
/// `norms[i]` becomes the squared norm of the f32 copies in f32 arithmetic
/// (see [`Norms32`] for what it promises). The weights' arithmetic is the
/// scalar one lane by lane (no fused multiply-add), so every kernel leaves
/// bit-identical weights. One call moves a whole lattice neighbourhood
/// (one layer of it), so the vector code keeps its constants in registers
/// across the rows and writes each row's f32 copies with one store per 16
/// nodes and column.
///
/// # Panics
/// If the nine slices differ in length, or the box reaches past them.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn nudge_box(
    kernel: Kernel,
    w: [&mut [f64]; 4],
    f: [&mut [f32]; 4],
    norms: &mut [f32],
    x: [f64; 4],
    lr: f64,
    start: usize,
    stride: usize,
    rows: usize,
    len: usize,
) {
    let n = w[0].len();
    assert!(w.iter().all(|c| c.len() == n) && f.iter().all(|c| c.len() == n) && norms.len() == n, "columns differ in length");
    if rows == 0 || len == 0 {
        return;
    }
    let last = (rows - 1).checked_mul(stride).and_then(|v| v.checked_add(start)).and_then(|v| v.checked_add(len));
    assert!(last.is_some_and(|e| e <= n), "the box reaches past the columns");
    if lr == 1.0 {
        // An exact copy: `w + (x - w)` can miss x by an ulp.
        copy_box(w, f, norms, x, start, stride, rows, len);
        return;
    }
    match kernel.runnable() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `runnable()` keeps these only where AVX-512F is present;
        // the box was checked to lie inside every column.
        Kernel::Avx512 | Kernel::Avx512F32 => unsafe { nudge_box_avx512(w, f, norms, x, lr, start, stride, rows, len) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX2.
        Kernel::Avx2 | Kernel::Avx2F32 => unsafe { nudge_box_avx2(w, f, norms, x, lr, start, stride, rows, len) },
        _ => nudge_box_plain(w, f, norms, x, lr, start, stride, rows, len),
    }
}

/// [`nudge_box`] at learning rate 1: the box becomes `x` (checked arguments).
#[allow(clippy::too_many_arguments)]
fn copy_box(w: [&mut [f64]; 4], f: [&mut [f32]; 4], norms: &mut [f32], x: [f64; 4], start: usize, stride: usize, rows: usize, len: usize) {
    let x32 = x.map(|c| c as f32);
    let sq = norm32(x32);
    for r in 0..rows {
        let o = start + r * stride;
        for c in 0..4 {
            w[c][o..o + len].fill(x[c]);
            f[c][o..o + len].fill(x32[c]);
        }
        norms[o..o + len].fill(sq);
    }
}

/// [`nudge_box`]'s plain loops (checked arguments).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn nudge_box_plain(
    mut w: [&mut [f64]; 4],
    mut f: [&mut [f32]; 4],
    norms: &mut [f32],
    x: [f64; 4],
    lr: f64,
    start: usize,
    stride: usize,
    rows: usize,
    len: usize,
) {
    for ((w, f), xc) in w.iter_mut().zip(f.iter_mut()).zip(x) {
        for r in 0..rows {
            let o = start + r * stride;
            for (wi, fi) in w[o..o + len].iter_mut().zip(f[o..o + len].iter_mut()) {
                *wi += lr * (xc - *wi);
                *fi = *wi as f32;
            }
        }
    }
    for r in 0..rows {
        let o = start + r * stride;
        for i in o..o + len {
            norms[i] = norm32([f[0][i], f[1][i], f[2][i], f[3][i]]);
        }
    }
}

/// [`nudge_box`] on AVX2: each row in blocks of 4 nodes, the four
/// columns together, the weights' arithmetic of [`nudge_box_plain`] lane
/// by lane (the same bits), the f32 copies converted from the new weights
/// and their squared norm in f32 as [`norm32`] writes it; the last nodes
/// of a row (fewer than 4) as one block ending at the row's end, which
/// overlaps the block before (masked stores are slow on AMD's AVX2 CPUs);
/// rows shorter than 4 one node at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn nudge_box_avx2(
    w: [&mut [f64]; 4],
    f: [&mut [f32]; 4],
    norms: &mut [f32],
    x: [f64; 4],
    lr: f64,
    start: usize,
    stride: usize,
    rows: usize,
    len: usize,
) {
    use std::arch::x86_64::*;
    let lv = _mm256_set1_pd(lr);
    let xv = x.map(|c| _mm256_set1_pd(c));
    let wp = w.map(|c| c.as_mut_ptr());
    let fp = f.map(|c| c.as_mut_ptr());
    let np = norms.as_mut_ptr();
    // One block of 4 nodes from `o`, from the weights `a` read there.
    let block = |o: usize, a: [__m256d; 4]| {
        let mut sq = _mm_setzero_ps();
        for c in 0..4 {
            // SAFETY: o + 4 <= end, inside the columns (checked by the
            // caller).
            let a = _mm256_add_pd(a[c], _mm256_mul_pd(lv, _mm256_sub_pd(xv[c], a[c])));
            _mm256_storeu_pd(wp[c].add(o), a);
            let copy = _mm256_cvtpd_ps(a);
            _mm_storeu_ps(fp[c].add(o), copy);
            let cc = _mm_mul_ps(copy, copy);
            sq = if c == 0 { cc } else { _mm_add_ps(sq, cc) };
        }
        _mm_storeu_ps(np.add(o), sq);
    };
    // SAFETY (loads): o + 4 <= end, inside the columns.
    let load = |o: usize| [0, 1, 2, 3].map(|c| _mm256_loadu_pd(wp[c].add(o)));
    for r in 0..rows {
        let (mut o, end) = (start + r * stride, start + r * stride + len);
        if len >= 4 {
            // Whole blocks, the row's last 1-3 nodes as a block ending at
            // the row's end: it overlaps the block before, so its weights
            // are read before any of the row is written, and the
            // overlapping lanes are written twice with the same values
            // (the same operations on the same inputs).
            let last = (end - 4, load(end - 4));
            while o + 4 <= end {
                block(o, load(o));
                o += 4;
            }
            if o < end {
                block(last.0, last.1);
            }
            continue;
        }
        while o < end {
            let mut copy = [0.0f32; 4];
            for c in 0..4 {
                // SAFETY: o < end, inside the columns.
                let p = wp[c].add(o);
                *p += lr * (x[c] - *p);
                copy[c] = *p as f32;
                *fp[c].add(o) = copy[c];
            }
            *np.add(o) = norm32(copy);
            o += 1;
        }
    }
}

/// The squared norm of an f32 copy, in f32: `((x^2 + y^2) + z^2) + w^2`,
/// each product and sum rounded (no fused multiply-add). Every kernel of
/// [`nudge_box`] writes exactly these bits, so the f32 norms, like the
/// weights, do not depend on the CPU.
#[inline]
pub fn norm32(f: [f32; 4]) -> f32 {
    f[0] * f[0] + f[1] * f[1] + f[2] * f[2] + f[3] * f[3]
}

/// Per node, the squared norm of its f32 copy computed in f32 as
/// [`norm32`] does, `+inf` or NaN for padding: within `24 u M^2` of the
/// f64 weights' squared norm (`u = 2^-24`, `M` bounding the components;
/// the copies change each square by at most `(2u + u^2) M^2`, four f32
/// roundings of partial sums at most `4 M^2` add `16 u M^2`). Used by
/// [`argmin_sq_dist_ties_dot`].
#[derive(Clone, Copy)]
pub struct Norms32<'a>(pub &'a [f32]);

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn nudge_box_avx512(
    w: [&mut [f64]; 4],
    f: [&mut [f32]; 4],
    norms: &mut [f32],
    x: [f64; 4],
    lr: f64,
    start: usize,
    stride: usize,
    rows: usize,
    len: usize,
) {
    if lr == 1.0 {
        // `1.0 * v` is `v`, bit for bit: the same arithmetic without the
        // product (the paper's first phase).
        nudge_rows_avx512::<true>(w, f, norms, x, lr, start, stride, rows, len);
    } else {
        nudge_rows_avx512::<false>(w, f, norms, x, lr, start, stride, rows, len);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn nudge_rows_avx512<const UNIT: bool>(
    w: [&mut [f64]; 4],
    f: [&mut [f32]; 4],
    norms: &mut [f32],
    x: [f64; 4],
    lr: f64,
    start: usize,
    stride: usize,
    rows: usize,
    len: usize,
) {
    use std::arch::x86_64::*;
    let lv = _mm512_set1_pd(lr);
    let xv = x.map(|c| _mm512_set1_pd(c));
    let wp = w.map(|c| c.as_mut_ptr());
    let fp = f.map(|c| c.as_mut_ptr());
    let np = norms.as_mut_ptr();
    // Row by row, the four columns together (their loads and stores
    // overlap; one mask per block).
    // Blocks of 16 start at multiples of 8 nodes: the columns are 64-byte
    // aligned, so an f64 vector (8 lanes) never straddles a cache line
    // (a straddling masked store is split in two).
    for r in 0..rows {
        let (first, end) = (start + r * stride, start + r * stride + len);
        let mut o = first & !7;
        while o < end {
            let m = (end - o).min(16);
            let k = (((1u32 << m) - 1) & !((1u32 << first.saturating_sub(o)) - 1)) as u16;
            let (klo, khi) = (k as u8, (k >> 8) as u8);
            let mut copies = [_mm512_setzero_ps(); 4];
            for c in 0..4 {
                // SAFETY: lanes outside `first..end` are masked off (the
                // block starts at most 7 nodes before `first`, at index 0
                // or later); the box lies inside the columns (checked by
                // the caller).
                let p = wp[c].add(o);
                let a = _mm512_maskz_loadu_pd(klo, p);
                let b = _mm512_maskz_loadu_pd(khi, p.add(8));
                let (da, db) = (_mm512_sub_pd(xv[c], a), _mm512_sub_pd(xv[c], b));
                let (da, db) = if UNIT { (da, db) } else { (_mm512_mul_pd(lv, da), _mm512_mul_pd(lv, db)) };
                let a = _mm512_add_pd(a, da);
                let b = _mm512_add_pd(b, db);
                _mm512_mask_storeu_pd(p, klo, a);
                _mm512_mask_storeu_pd(p.add(8), khi, b);
                let ab = _mm512_insertf64x4::<1>(
                    _mm512_castps_pd(_mm512_castps256_ps512(_mm512_cvtpd_ps(a))),
                    _mm256_castps_pd(_mm512_cvtpd_ps(b)),
                );
                copies[c] = _mm512_castpd_ps(ab);
                _mm512_mask_storeu_ps(fp[c].add(o), k, copies[c]);
            }
            // Unfused, in `norm32`'s order: every level writes the same
            // norm bits (a fused chain rounds differently).
            let [cx, cy, cz, cw] = copies;
            let sq = _mm512_add_ps(_mm512_mul_ps(cx, cx), _mm512_mul_ps(cy, cy));
            let sq = _mm512_add_ps(_mm512_add_ps(sq, _mm512_mul_ps(cz, cz)), _mm512_mul_ps(cw, cw));
            _mm512_mask_storeu_ps(np.add(o), k, sq);
            o += 16;
        }
    }
}

/// Scalar search over `start..n`, continuing from `best` (ties keep the
/// earlier, i.e. lower, index because the comparison is strict).
#[inline(always)]
fn scalar(w: Weights<'_>, q: [f64; 4], start: usize, mut best: (usize, f64)) -> (usize, f64) {
    for i in start..w.x.len() {
        let dx = w.x[i] - q[0];
        let dy = w.y[i] - q[1];
        let dz = w.z[i] - q[2];
        let dw = w.w[i] - q[3];
        let d = dx * dx + dy * dy + dz * dz + dw * dw;
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// The exact f64 distance of node `i`, in the scalar kernel's order.
///
/// # Safety
/// `i < w.x.len()` (all four arrays have that length).
#[inline(always)]
unsafe fn exact_at(w: &Weights<'_>, q: [f64; 4], i: usize) -> f64 {
    let dx = *w.x.get_unchecked(i) - q[0];
    let dy = *w.y.get_unchecked(i) - q[1];
    let dz = *w.z.get_unchecked(i) - q[2];
    let dw = *w.w.get_unchecked(i) - q[3];
    dx * dx + dy * dy + dz * dz + dw * dw
}

/// Largest weight or query magnitude the f32 screen accepts: 2^60, so every
/// f32 intermediate stays below 16 * 2^120 = 2^124 < f32::MAX.
const SCREEN_LIMIT: f64 = 1_152_921_504_606_846_976.0;
/// `M` is never taken below 2^-40, so that `u M^2 >= 2^-104` dwarfs the
/// absolute (underflow) error of f32 arithmetic, at most 2^-126 per
/// operation even with flush-to-zero / denormals-are-zero set.
const SCREEN_M_FLOOR: f64 = 9.094_947_017_729_282e-13;
/// `T / M^2 = 2^-13 = 2048 u` with `u = 2^-24`.
const SCREEN_T_PER_M2: f64 = 1.220_703_125e-4;
/// `1 + 2^-20`: rounds the threshold up past its own f64/f32 rounding.
const SCREEN_ROUND_UP: f64 = 1.000_000_953_674_316_4;

/// The slack `T` of the f32 screen for weights bounded by `max_abs` and the
/// query `q`, or `None` if the screen cannot be trusted (a non-finite or
/// huge query, huge or NaN `max_abs`); the caller then runs f64 code.
///
/// Derivation. Let `u = 2^-24`, `v = 2^-53`, and `M >= |w_k|, |q_k|` for
/// the four components (floored at 2^-40, see above). For one component,
/// with `t = w - q` (exact, `|t| <= 2M`):
///
/// * `w' = fl32(w)`, `q' = fl32(q)`: `|(w' - q') - t| <= 2uM`;
/// * `a = fl32(w' - q')`: `|a - t| <= 2uM + u|w' - q'| <= 4uM + 2u^2 M =: A`;
/// * `|a^2 - t^2| = |a - t| |a + t| <= A (4M + A)`, and rounding the
///   square adds `u a^2 <= u (2M + A)^2`: in all `<= 20 uM^2 + O(u^2 M^2)`.
///
/// The four squares are non-negative, sum to at most `16 M^2 (1 + O(u))`,
/// and three f32 additions add at most `((1+u)^3 - 1)` times that, `48 uM^2`.
/// So `|d32 - D| <= 4 * 20 uM^2 + 48 uM^2 = 128 uM^2` (plus `O(u^2 M^2)`),
/// `D` the exact real distance. The same argument in f64 (the inputs are
/// exact there) gives `|d64 - D| <= 96 vM^2 < 2^-22 uM^2`. Hence
/// `|d32 - d64| <= E := 129 uM^2` for every node.
///
/// If `i*` is the f64 winner and `j` any node with `d32(j) = m32`, then
/// `d32(i*) <= d64(i*) + E <= d64(j) + E <= d32(j) + 2E = m32 + 2E`, so the
/// candidates `{i : d32(i) <= m32 + T}` contain `i*` whenever `T >= 2E =
/// 258 uM^2`. We take `T = 2048 uM^2 = 2^-13 M^2`, a safety factor of ~7.9
/// that also covers the `O(u^2)` terms, the rounding of `M^2` and the
/// underflow terms. (The AVX-512 keyed screen adds the squares with fused
/// multiply-adds: one rounding of `a^2 + s` instead of two, which can only
/// shrink the error, so the same bound holds.) (The blocked kernels form `m32 + T` in f64 and round
/// it up by `1 + 2^-20` before its conversion to f32; the keyed ones see
/// `key_threshold`.) Re-measuring every candidate exactly and keeping the
/// smallest (lowest index on ties) gives `i*` and `d64(i*)`, as the scalar
/// kernel does.
#[inline(always)]
pub fn screen_slack(max_abs: f64, q: [f64; 4]) -> Option<f64> {
    let ok = max_abs <= SCREEN_LIMIT
        && q[0].abs() <= SCREEN_LIMIT
        && q[1].abs() <= SCREEN_LIMIT
        && q[2].abs() <= SCREEN_LIMIT
        && q[3].abs() <= SCREEN_LIMIT;
    if !ok {
        return None;
    }
    let m = max_abs.max(q[0].abs()).max(q[1].abs()).max(q[2].abs()).max(q[3].abs()).max(SCREEN_M_FLOOR);
    Some(m * m * SCREEN_T_PER_M2)
}

/// The f32 candidate threshold `m32 + T`, rounded up (infinite for an
/// infinite `m32`).
#[inline(always)]
fn threshold(m32: f32, slack: f64) -> f32 {
    ((m32 as f64 + slack) * SCREEN_ROUND_UP) as f32
}

/// Nodes screened per block; the f32 distances of one block live on the
/// stack (4 KiB). Larger maps run block after block, each screened against
/// the running minimum (never below the final one, so still a superset).
const BLOCK: usize = 1024;

/// The f32 distances of one block, aligned so that each 64-byte store and
/// the load that reads it back stay within one cache line.
#[repr(C, align(64))]
struct Scratch([f32; BLOCK]);

/// Lane minima to one answer: smallest distance, then lowest index.
#[inline(always)]
fn reduce_lanes(d: &[f64], idx: &[i64]) -> (usize, f64) {
    let mut best = (usize::MAX, f64::INFINITY);
    for (&dl, &il) in d.iter().zip(idx) {
        let il = il as usize;
        if dl < best.1 || (dl == best.1 && il < best.0) {
            best = (il, dl);
        }
    }
    if best.0 == usize::MAX {
        best.0 = 0;
    }
    best
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn avx2(w: &Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let (qx, qy, qz, qw) = (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(q[3]));
    // Squared distances of the 4 weights at offset o, in the common order.
    let dist = |o: usize| {
        // SAFETY: callers keep o + 4 <= n; loads are unaligned.
        let dx = _mm256_sub_pd(_mm256_loadu_pd(w.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_pd(_mm256_loadu_pd(w.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_pd(_mm256_loadu_pd(w.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_pd(_mm256_loadu_pd(w.w.as_ptr().add(o)), qw);
        _mm256_add_pd(
            _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
            _mm256_mul_pd(dw, dw),
        )
    };
    // Two independent accumulators (even and odd blocks of 4), as in the
    // AVX-512 kernel.
    let inf = _mm256_set1_pd(f64::INFINITY);
    let none = _mm256_set1_epi64x(-1);
    let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
    let mut idx0 = _mm256_set_epi64x(3, 2, 1, 0);
    let mut idx1 = _mm256_set_epi64x(7, 6, 5, 4);
    let step = _mm256_set1_epi64x(8);
    let pairs = n / 8;
    for c in 0..pairs {
        let o = c * 8;
        let d0 = dist(o);
        let d1 = dist(o + 4);
        let lt0 = _mm256_cmp_pd::<_CMP_LT_OQ>(d0, b0);
        let lt1 = _mm256_cmp_pd::<_CMP_LT_OQ>(d1, b1);
        b0 = _mm256_blendv_pd(b0, d0, lt0);
        b1 = _mm256_blendv_pd(b1, d1, lt1);
        i0 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i0), _mm256_castsi256_pd(idx0), lt0));
        i1 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i1), _mm256_castsi256_pd(idx1), lt1));
        idx0 = _mm256_add_epi64(idx0, step);
        idx1 = _mm256_add_epi64(idx1, step);
    }
    let mut done = pairs * 8;
    if n - done >= 4 {
        let d0 = dist(done);
        let lt0 = _mm256_cmp_pd::<_CMP_LT_OQ>(d0, b0);
        b0 = _mm256_blendv_pd(b0, d0, lt0);
        i0 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i0), _mm256_castsi256_pd(idx0), lt0));
        done += 4;
    }
    let mut d = [0.0f64; 8];
    let mut i = [0i64; 8];
    _mm256_storeu_pd(d.as_mut_ptr(), b0);
    _mm256_storeu_pd(d.as_mut_ptr().add(4), b1);
    _mm256_storeu_si256(i.as_mut_ptr() as *mut __m256i, i0);
    _mm256_storeu_si256(i.as_mut_ptr().add(4) as *mut __m256i, i1);
    let head = reduce_lanes(&d, &i);
    scalar(*w, q, done, head)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512(w: &Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let (qx, qy, qz, qw) = (_mm512_set1_pd(q[0]), _mm512_set1_pd(q[1]), _mm512_set1_pd(q[2]), _mm512_set1_pd(q[3]));
    // Squared distances of the 8 weights at offset o, in the common order.
    let dist = |o: usize| {
        // SAFETY: callers keep o + 8 <= n; loads are unaligned.
        let dx = _mm512_sub_pd(_mm512_loadu_pd(w.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_pd(_mm512_loadu_pd(w.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_pd(_mm512_loadu_pd(w.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_pd(_mm512_loadu_pd(w.w.as_ptr().add(o)), qw);
        _mm512_add_pd(
            _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz)),
            _mm512_mul_pd(dw, dw),
        )
    };
    // Two independent accumulators (even and odd blocks of 8) halve the
    // compare-and-blend dependency chain that bounds this loop.
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(-1);
    let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
    let mut idx0 = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
    let mut idx1 = _mm512_add_epi64(idx0, _mm512_set1_epi64(8));
    let step = _mm512_set1_epi64(16);
    let pairs = n / 16;
    for c in 0..pairs {
        let o = c * 16;
        let d0 = dist(o);
        let d1 = dist(o + 8);
        let m0 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d0, b0);
        let m1 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d1, b1);
        b0 = _mm512_mask_blend_pd(m0, b0, d0);
        i0 = _mm512_mask_blend_epi64(m0, i0, idx0);
        b1 = _mm512_mask_blend_pd(m1, b1, d1);
        i1 = _mm512_mask_blend_epi64(m1, i1, idx1);
        idx0 = _mm512_add_epi64(idx0, step);
        idx1 = _mm512_add_epi64(idx1, step);
    }
    let mut done = pairs * 16;
    if n - done >= 8 {
        let d0 = dist(done);
        let m0 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d0, b0);
        b0 = _mm512_mask_blend_pd(m0, b0, d0);
        i0 = _mm512_mask_blend_epi64(m0, i0, idx0);
        done += 8;
    }
    // Merge lane by lane: smaller distance, then lower index (-1: unset).
    let lt = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(b1, b0);
    let eq =
        _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b1, b0) & _mm512_cmplt_epi64_mask(i1, i0) & _mm512_cmpge_epi64_mask(i1, _mm512_setzero_si512());
    let take1 = lt | eq;
    let b = _mm512_mask_blend_pd(take1, b0, b1);
    let i = _mm512_mask_blend_epi64(take1, i0, i1);
    // Across lanes: the minimum, then the lowest index holding it.
    let min = _mm512_reduce_min_pd(b);
    let head = if min < f64::INFINITY {
        let at = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b, _mm512_set1_pd(min));
        (_mm512_mask_reduce_min_epi64(at, i) as usize, min)
    } else {
        (0, f64::INFINITY)
    };
    scalar(*w, q, done, head)
}

/// Blocked f32 screen (8 lanes) plus exact f64 verification, for maps too
/// large for keys; `slack` from [`screen_slack`]. Pass 1 stores a block's
/// f32 distances and their minimum, pass 2 measures exactly every node of
/// the block within `slack` of the running minimum.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
unsafe fn avx2_f32_blocked(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 8;
    let (qx, qy, qz, qw) =
        (_mm256_set1_ps(q[0] as f32), _mm256_set1_ps(q[1] as f32), _mm256_set1_ps(q[2] as f32), _mm256_set1_ps(q[3] as f32));
    let dist = |o: usize| {
        // SAFETY: callers keep o + 8 <= body <= n = s.*.len().
        let dx = _mm256_sub_ps(_mm256_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_ps(_mm256_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_ps(_mm256_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_ps(_mm256_loadu_ps(s.w.as_ptr().add(o)), qw);
        _mm256_add_ps(
            _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz)),
            _mm256_mul_ps(dw, dw),
        )
    };
    let mut scratch = MaybeUninit::<Scratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let inf = _mm256_set1_ps(f32::INFINITY);
    let mut m32 = f32::INFINITY;
    let mut best = (0usize, f64::INFINITY);
    let mut start = 0;
    while start < body {
        let end = (start + BLOCK).min(body);
        // Pass 1: f32 distances to the scratch, and their minimum. `min_ps`
        // returns its second operand when either is NaN, so the running
        // minimum never becomes NaN.
        let (mut a0, mut a1) = (inf, inf);
        let mut o = start;
        while o + 16 <= end {
            let d0 = dist(o);
            let d1 = dist(o + 8);
            _mm256_storeu_ps(sp.add(o - start), d0);
            _mm256_storeu_ps(sp.add(o - start + 8), d1);
            a0 = _mm256_min_ps(d0, a0);
            a1 = _mm256_min_ps(d1, a1);
            o += 16;
        }
        if o < end {
            let d0 = dist(o);
            _mm256_storeu_ps(sp.add(o - start), d0);
            a0 = _mm256_min_ps(d0, a0);
        }
        let a = _mm256_min_ps(a0, a1);
        let h = _mm_min_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps::<1>(a));
        let h = _mm_min_ps(h, _mm_movehl_ps(h, h));
        let h = _mm_min_ss(h, _mm_shuffle_ps::<1>(h, h));
        let bm = _mm_cvtss_f32(h);
        if bm < m32 {
            m32 = bm;
        }
        // Pass 2: exact f64 distances of the candidates, in index order.
        let t = _mm256_set1_ps(threshold(m32, slack));
        let mut o = start;
        while o < end {
            let d = _mm256_loadu_ps(sp.add(o - start));
            let mut k = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(d, t)) as u32;
            while k != 0 {
                let i = o + k.trailing_zeros() as usize;
                let e = exact_at(w, q, i);
                if e < best.1 {
                    best = (i, e);
                }
                k &= k - 1;
            }
            o += 8;
        }
        start = end;
    }
    // The unscreened tail (fewer than 8 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// Blocked f32 screen (16 lanes) plus exact f64 verification, as
/// [`avx2_f32_blocked`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline(never)]
unsafe fn avx512_f32_blocked(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    let (qx, qy, qz, qw) =
        (_mm512_set1_ps(q[0] as f32), _mm512_set1_ps(q[1] as f32), _mm512_set1_ps(q[2] as f32), _mm512_set1_ps(q[3] as f32));
    let dist = |o: usize| {
        // SAFETY: callers keep o + 16 <= body <= n = s.*.len().
        let dx = _mm512_sub_ps(_mm512_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_ps(_mm512_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_ps(_mm512_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_ps(_mm512_loadu_ps(s.w.as_ptr().add(o)), qw);
        _mm512_add_ps(
            _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)), _mm512_mul_ps(dz, dz)),
            _mm512_mul_ps(dw, dw),
        )
    };
    let mut scratch = MaybeUninit::<Scratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let inf = _mm512_set1_ps(f32::INFINITY);
    let mut m32 = f32::INFINITY;
    let mut best = (0usize, f64::INFINITY);
    let mut start = 0;
    while start < body {
        let end = (start + BLOCK).min(body);
        // Pass 1: f32 distances to the scratch, and their minimum (NaN-safe
        // operand order as in the AVX2 version).
        let (mut a0, mut a1) = (inf, inf);
        let mut o = start;
        while o + 32 <= end {
            let d0 = dist(o);
            let d1 = dist(o + 16);
            _mm512_storeu_ps(sp.add(o - start), d0);
            _mm512_storeu_ps(sp.add(o - start + 16), d1);
            a0 = _mm512_min_ps(d0, a0);
            a1 = _mm512_min_ps(d1, a1);
            o += 32;
        }
        if o < end {
            let d0 = dist(o);
            _mm512_storeu_ps(sp.add(o - start), d0);
            a0 = _mm512_min_ps(d0, a0);
        }
        let bm = _mm512_reduce_min_ps(_mm512_min_ps(a0, a1));
        if bm < m32 {
            m32 = bm;
        }
        // Pass 2: exact f64 distances of the candidates, in index order.
        let t = _mm512_set1_ps(threshold(m32, slack));
        let mut o = start;
        while o < end {
            let d = _mm512_loadu_ps(sp.add(o - start));
            let mut k = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(d, t) as u32;
            while k != 0 {
                let i = o + k.trailing_zeros() as usize;
                let e = exact_at(w, q, i);
                if e < best.1 {
                    best = (i, e);
                }
                k &= k - 1;
            }
            o += 16;
        }
        start = end;
    }
    // The unscreened tail (fewer than 16 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// Keys the keyed screens keep on the stack (16 KiB) for their slow path;
/// larger maps recompute them.
const SCRATCH_KEYS: usize = 4096;

#[repr(C, align(64))]
struct KeyScratch([u32; SCRATCH_KEYS]);

/// Index bits a screening key may carry (maps of up to 2^16 nodes; larger
/// ones take the blocked kernels).
const KEY_BITS_MAX: u32 = 16;

/// The number of low key bits that hold a node index below `body`, where
/// `body >= 1`.
#[inline(always)]
fn key_bits(body: usize) -> u32 {
    (usize::BITS - (body - 1).leading_zeros()).max(1)
}

/// The key threshold of the keyed screens, or `None` when the smallest key
/// is not finite (every distance infinite or NaN; the caller then searches
/// exactly). `t32 >= T` is the slack of [`screen_slack`] as an f32.
///
/// A key is `(bits(d32) & !mask) | index` with `mask = 2^b - 1`, `b <= 16`.
/// For `d32 >= 0` the f32 bit pattern is monotone in the value, so keys
/// order by truncated distance `f = from_bits(bits(d32) & !mask) <= d32`,
/// then index, and `bits(d32) < bits(f) + 2^b`. Let `K` be the smallest
/// key, `j` its index and `f_min` its truncated distance. Then
/// `m32 <= d32(j) < from_bits(bits(f_min) + 2^b) <= up`, where
/// `up := from_bits(bits(f_min) + 2^(b+2))`, and every f32 candidate `i` (`d32(i) <= m32 + T`) has
/// `f(i) <= d32(i) <= up + T <= thr`, `thr` being `up + t32` rounded to f32
/// and then moved one ulp up (round-to-nearest errs by at most half an ulp;
/// the sum is at least `T >= 2^-93`, so no flush-to-zero either). That is,
/// `key(i) <= TK := (bits(thr) & !mask) | mask`. So the keys `<= TK` cover
/// the f64 winner; if `K` is the only one, `j` *is* the winner. All integer
/// steps but one f32 addition, to keep the search's critical path short.
#[inline(always)]
fn key_threshold(k_min: u32, bits: u32, t32: f32) -> Option<u32> {
    let mask = (1u32 << bits) - 1;
    let f_bits = k_min & !mask;
    if f_bits >= f32::INFINITY.to_bits() {
        return None;
    }
    let up = f32::from_bits(f_bits + (4 << bits));
    let thr = (up + t32).to_bits() + 1;
    Some((thr & !mask) | mask)
}

/// `T` of [`screen_slack`] as an f32 no smaller than it.
#[inline(always)]
fn slack32(slack: f64) -> f32 {
    (slack * SCREEN_ROUND_UP) as f32
}

/// f32 screen (8 lanes of keys) plus exact f64 verification; `slack` from
/// [`screen_slack`]. One pass keeps, per lane, the two smallest keys (see
/// [`key_threshold`]): when only one key in all lanes is under the
/// threshold, its index is the answer without a second pass. Otherwise the
/// keys are recomputed and every node under the threshold is measured
/// exactly.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn avx2_f32(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 8;
    if body == 0 {
        return scalar(*w, q, 0, (0, f64::INFINITY));
    }
    let bits = key_bits(body);
    if bits > KEY_BITS_MAX {
        return avx2_f32_blocked(w, s, q, slack);
    }
    let mask = (1u32 << bits) - 1;
    let t32 = slack32(slack);
    let (qx, qy, qz, qw) =
        (_mm256_set1_ps(q[0] as f32), _mm256_set1_ps(q[1] as f32), _mm256_set1_ps(q[2] as f32), _mm256_set1_ps(q[3] as f32));
    let keep = _mm256_set1_epi32(!mask as i32);
    let key = |o: usize, idx: __m256i| {
        // SAFETY: callers keep o + 8 <= body <= n = s.*.len().
        let dx = _mm256_sub_ps(_mm256_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_ps(_mm256_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_ps(_mm256_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_ps(_mm256_loadu_ps(s.w.as_ptr().add(o)), qw);
        let d = _mm256_add_ps(
            _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz)),
            _mm256_mul_ps(dw, dw),
        );
        _mm256_or_si256(_mm256_and_si256(_mm256_castps_si256(d), keep), idx)
    };
    let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let step = _mm256_set1_epi32(8);
    let mut idx = iota;
    let mut m1 = _mm256_set1_epi32(-1);
    let mut m2 = m1;
    // Keys go to the scratch too (if they fit) for the slow path.
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<u32>();
    let keep_keys = body <= SCRATCH_KEYS;
    let mut o = 0;
    while o < body {
        let k = key(o, idx);
        if keep_keys {
            _mm256_store_si256(sp.add(o).cast(), k);
        }
        m2 = _mm256_min_epu32(m2, _mm256_max_epu32(m1, k));
        m1 = _mm256_min_epu32(m1, k);
        idx = _mm256_add_epi32(idx, step);
        o += 8;
    }
    let v = _mm_min_epu32(_mm256_castsi256_si128(m1), _mm256_extracti128_si256::<1>(m1));
    let v = _mm_min_epu32(v, _mm_shuffle_epi32::<0x4E>(v));
    let v = _mm_min_epu32(v, _mm_shuffle_epi32::<0xB1>(v));
    let k_min = _mm_cvtsi128_si32(v) as u32;
    let Some(tk) = key_threshold(k_min, bits, t32) else {
        return avx2(w, q);
    };
    let tkv = _mm256_set1_epi32(tk as i32);
    // Unsigned a <= t as min(a, t) == a.
    let le = |a: __m256i| _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_min_epu32(a, tkv), a))) as u32;
    let best = if le(m2) == 0 && le(m1).count_ones() == 1 {
        let j = (k_min & mask) as usize;
        (j, exact_at(w, q, j))
    } else {
        // Exact f64 distances of the candidates, 4 lanes at a time, as the
        // f64 kernel keeps them (lane-wise best, then lowest index).
        let (qx, qy, qz, qw) = (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(q[3]));
        let dist = |o: usize| {
            // SAFETY: o + 4 <= body <= n.
            let dx = _mm256_sub_pd(_mm256_loadu_pd(w.x.as_ptr().add(o)), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(w.y.as_ptr().add(o)), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(w.z.as_ptr().add(o)), qz);
            let dw = _mm256_sub_pd(_mm256_loadu_pd(w.w.as_ptr().add(o)), qw);
            _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
                _mm256_mul_pd(dw, dw),
            )
        };
        let lane_bits = _mm256_setr_epi64x(1, 2, 4, 8);
        // Lanes whose bit is set in `c` (low 4 bits), as an f64 mask.
        let lanes = |c: u32| {
            let b = _mm256_and_si256(_mm256_set1_epi64x(c as i64), lane_bits);
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(b, lane_bits))
        };
        let inf = _mm256_set1_pd(f64::INFINITY);
        let none = _mm256_set1_epi64x(-1);
        let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
        let iota4 = _mm256_setr_epi64x(0, 1, 2, 3);
        let mut idx = iota;
        let mut o = 0;
        while o < body {
            let k = if keep_keys { _mm256_load_si256(sp.add(o).cast()) } else { key(o, idx) };
            let c = le(k);
            if c & 0xF != 0 {
                let d = dist(o);
                let lt = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, b0), lanes(c));
                b0 = _mm256_blendv_pd(b0, d, lt);
                let at = _mm256_add_epi64(iota4, _mm256_set1_epi64x(o as i64));
                i0 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i0), _mm256_castsi256_pd(at), lt));
            }
            if c >> 4 != 0 {
                let d = dist(o + 4);
                let lt = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, b1), lanes(c >> 4));
                b1 = _mm256_blendv_pd(b1, d, lt);
                let at = _mm256_add_epi64(iota4, _mm256_set1_epi64x(o as i64 + 4));
                i1 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i1), _mm256_castsi256_pd(at), lt));
            }
            idx = _mm256_add_epi32(idx, step);
            o += 8;
        }
        let mut d = [0.0f64; 8];
        let mut i = [0i64; 8];
        _mm256_storeu_pd(d.as_mut_ptr(), b0);
        _mm256_storeu_pd(d.as_mut_ptr().add(4), b1);
        _mm256_storeu_si256(i.as_mut_ptr() as *mut __m256i, i0);
        _mm256_storeu_si256(i.as_mut_ptr().add(4) as *mut __m256i, i1);
        reduce_lanes(&d, &i)
    };
    // The unscreened tail (fewer than 8 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// f32 screen (16 lanes of keys) plus exact f64 verification, as
/// [`avx2_f32`]; the slow path verifies candidates 8 at a time in f64.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_f32<const TIES: bool>(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    if body == 0 {
        return scalar(*w, q, 0, (0, f64::INFINITY));
    }
    let bits = key_bits(body);
    if bits > KEY_BITS_MAX {
        return avx512_f32_blocked(w, s, q, slack);
    }
    let mask = (1u32 << bits) - 1;
    let t32 = slack32(slack);
    let (qx, qy, qz, qw) =
        (_mm512_set1_ps(q[0] as f32), _mm512_set1_ps(q[1] as f32), _mm512_set1_ps(q[2] as f32), _mm512_set1_ps(q[3] as f32));
    let keep = _mm512_set1_epi32(!mask as i32);
    let key = |o: usize, idx: __m512i| {
        // SAFETY: callers keep o + 16 <= body <= n = s.*.len().
        let dx = _mm512_sub_ps(_mm512_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_ps(_mm512_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_ps(_mm512_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_ps(_mm512_loadu_ps(s.w.as_ptr().add(o)), qw);
        // Fused: each square is added with one rounding instead of two,
        // so the error stays inside the bound of `screen_slack`.
        let d = _mm512_fmadd_ps(dw, dw, _mm512_fmadd_ps(dz, dz, _mm512_fmadd_ps(dy, dy, _mm512_mul_ps(dx, dx))));
        if TIES {
            // Keys are the bare f32 bits (ordered like the values, d >= 0):
            // the candidate list below finds the indices.
            _mm512_castps_si512(d)
        } else {
            // (d & keep) | idx
            _mm512_ternarylogic_epi32::<0xEA>(_mm512_castps_si512(d), keep, idx)
        }
    };
    let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let step = _mm512_set1_epi32(16);
    let mut idx = iota;
    let mut m1 = _mm512_set1_epi32(-1);
    let mut m2 = m1;
    // Keys go to the scratch too (if they fit) for the slow path.
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<u32>();
    let keep_keys = body <= SCRATCH_KEYS;
    // The bare keys of TIES need the scratch (the caller checks).
    debug_assert!(!TIES || keep_keys);
    let mut o = 0;
    // Two copies of the loop, so the scratch test is not in the loop.
    if keep_keys {
        while o < body {
            let k = key(o, idx);
            _mm512_store_si512(sp.add(o).cast(), k);
            if !TIES {
                m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            }
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    } else {
        while o < body {
            let k = key(o, idx);
            m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    }
    // Smallest key, broadcast by a butterfly of 1-cycle integer minima.
    let v = _mm512_min_epu32(m1, _mm512_shuffle_i32x4::<0x4E>(m1, m1));
    let v = _mm512_min_epu32(v, _mm512_shuffle_i32x4::<0xB1>(v, v));
    let v = _mm512_min_epu32(v, _mm512_shuffle_epi32::<0x4E>(v));
    let v = _mm512_min_epu32(v, _mm512_shuffle_epi32::<0xB1>(v));
    let k_min = _mm_cvtsi128_si32(_mm512_castsi512_si128(v)) as u32;
    let tk = if TIES {
        // Candidates: d32 <= m32 + T, the sum rounded and moved one ulp up.
        if k_min >= f32::INFINITY.to_bits() {
            None
        } else {
            Some((f32::from_bits(k_min) + t32).to_bits() + 1)
        }
    } else {
        key_threshold(k_min, bits, t32)
    };
    let Some(tk) = tk else {
        return avx512(w, q);
    };
    let tkv = _mm512_set1_epi32(tk as i32);
    // With TIES (and the scratch in use) m2 was not kept: the candidate
    // list below decides, one candidate or many.
    let single =
        if TIES && keep_keys { false } else { _mm512_cmple_epu32_mask(m2, tkv) == 0 && _mm512_cmple_epu32_mask(m1, tkv).count_ones() == 1 };
    let best = if single {
        let j = (k_min & mask) as usize;
        (j, exact_at(w, q, j))
    } else {
        // Exact f64 distances of the candidates, 8 lanes at a time, as the
        // f64 kernel keeps them (lane-wise best, then lowest index).
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q[0]), _mm512_set1_pd(q[1]), _mm512_set1_pd(q[2]), _mm512_set1_pd(q[3]));
        let qv = [qx, qy, qz, qw];
        let inf = _mm512_set1_pd(f64::INFINITY);
        let none = _mm512_set1_epi64(-1);
        let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
        if keep_keys {
            // Each block's candidate lanes, one mask store per block
            // (which blocks hold candidates is data-dependent and
            // mispredicted often, ties spanning lattice patches), then the
            // exact distances of the candidate halves only.
            let mut masks = MaybeUninit::<BlockMasks>::uninit();
            let mp = masks.as_mut_ptr().cast::<u16>();
            let blocks = body / 16;
            if blocks > 0 {
                // SAFETY: the last group of 16 masks lies inside the
                // struct (blocks <= SCRATCH_KEYS / 16), 32-byte aligned.
                _mm256_store_si256(mp.add((blocks - 1) / 16 * 16).cast(), _mm256_setzero_si256());
            }
            let mut o = 0;
            while o < body {
                // SAFETY: o / 16 < blocks.
                mp.add(o / 16).write(_mm512_cmple_epu32_mask(_mm512_load_si512(sp.add(o).cast()), tkv));
                o += 16;
            }
            // SAFETY: masks 0..blocks written, the rest of their group
            // zeroed; 16 * blocks = body <= n.
            return verify_masked(w, q, &*masks.as_ptr(), blocks);
        }
        let mut idx = iota;
        let mut o = 0;
        while o < body {
            let k = key(o, idx);
            let c = _mm512_cmple_epu32_mask(k, tkv);
            if c != 0 {
                let (lo, hi) = (c as u8, (c >> 8) as u8);
                // SAFETY: o + 16 <= body <= n.
                if lo != 0 {
                    fold8(&mut b0, &mut i0, exact8(w, qv, o), lo, o);
                }
                if hi != 0 {
                    fold8(&mut b1, &mut i1, exact8(w, qv, o + 8), hi, o + 8);
                }
            }
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
        merge_two_avx512(b0, b1, i0, i1)
    };
    // The unscreened tail (fewer than 16 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// [`argmin_sq_dist_screened_ties`] with a cheaper screen: the key of a
/// node is `|w|^2 - 2 w.q` in f32 (`norms` from [`Norms32`]), four fused
/// multiply-adds per 16 nodes instead of eight operations; it differs from
/// the squared distance by `|q|^2`, the same for every node, so the same
/// nodes are near the smallest. The same answer, bit for bit.
///
/// Error bound (as in [`screen_slack`], `u = 2^-24`): the norms are within
/// `24 u M^2`; the f32 copies of `w` and `q` change each product `w_c q_c`
/// by at most `(2u + u^2) M^2`, so `2 w.q` by `16 u M^2`; the four fused
/// steps round partial sums of at most `4 M^2 + 8 M^2` by `48 u M^2`: in
/// all `E = 88 u M^2 + O(u^2 M^2)`, and candidates within `T = 2048 u M^2
/// > 2E` of the smallest key contain the winner. Padding (infinite copies)
/// gives NaN or `+inf` keys, never candidates.
///
/// # Panics
/// If the arrays differ in length.
#[inline]
pub fn argmin_sq_dist_ties_dot(kernel: Kernel, w: Weights<'_>, s: Weights32<'_>, norms: Norms32<'_>, q: [f64; 4]) -> (usize, f64) {
    let kernel = kernel.runnable();
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx512F32 {
        let n = w.x.len();
        assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
        assert!(
            s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n && norms.0.len() == n,
            "f32 weight arrays or norms differ in length from the f64 ones"
        );
        let body = n - n % 16;
        if let Some(t) = screen_slack(s.max_abs, q).filter(|_| (16..=SCRATCH_KEYS).contains(&body)) {
            // SAFETY: AVX-512F is present (`runnable()` above); lengths
            // checked above; the keys fit the scratch.
            if let Some(r) = unsafe { avx512_ties_dot(&w, &s, norms.0, q, t) } {
                return r;
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx2F32 {
        let n = w.x.len();
        assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
        assert!(
            s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n && norms.0.len() == n,
            "f32 weight arrays or norms differ in length from the f64 ones"
        );
        let body = n - n % 8;
        if let Some(t) = screen_slack(s.max_abs, q).filter(|_| (8..=SCRATCH_KEYS).contains(&body)) {
            // SAFETY: AVX2 and FMA are present (`runnable()` above);
            // lengths checked above; the keys fit the scratch.
            if let Some(r) = unsafe { avx2_ties_dot(&w, &s, norms.0, q, t) } {
                return r;
            }
        }
    }
    argmin_sq_dist_screened_ties(kernel, w, Some(s), q)
}

/// [`avx512_ties_dot`] on AVX2 (8 lanes of f32 keys, the same fused
/// multiply-adds, so the same error bound); the candidates' exact f64
/// distances in index order, then the tail (`n % 8` nodes) exactly.
///
/// # Safety
/// AVX2 and FMA; every array has length `n` with `8 <= n - n % 8 <=
/// SCRATCH_KEYS`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn avx2_ties_dot(w: &Weights<'_>, s: &Weights32<'_>, norms: &[f32], q: [f64; 4], slack: f64) -> Option<(usize, f64)> {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 8;
    debug_assert!((8..=SCRATCH_KEYS).contains(&body));
    let m2q = q.map(|c| _mm256_set1_ps(-2.0 * c as f32));
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let key = |o: usize| {
        // SAFETY: callers keep o + 8 <= body <= n, every array's length;
        // the scratch holds SCRATCH_KEYS >= body keys.
        let k = _mm256_fmadd_ps(
            _mm256_loadu_ps(s.w.as_ptr().add(o)),
            m2q[3],
            _mm256_fmadd_ps(
                _mm256_loadu_ps(s.z.as_ptr().add(o)),
                m2q[2],
                _mm256_fmadd_ps(
                    _mm256_loadu_ps(s.y.as_ptr().add(o)),
                    m2q[1],
                    _mm256_fmadd_ps(_mm256_loadu_ps(s.x.as_ptr().add(o)), m2q[0], _mm256_loadu_ps(norms.as_ptr().add(o))),
                ),
            ),
        );
        _mm256_store_ps(sp.add(o), k);
        k
    };
    // NaN keys (padding) never lower a minimum (min_ps gives its second
    // operand); four running minima for throughput.
    let mut m = [_mm256_set1_ps(f32::INFINITY); 4];
    let mut o = 0;
    while o + 32 <= body {
        for (j, mj) in m.iter_mut().enumerate() {
            *mj = _mm256_min_ps(key(o + 8 * j), *mj);
        }
        o += 32;
    }
    while o < body {
        m[0] = _mm256_min_ps(key(o), m[0]);
        o += 8;
    }
    let m1 = _mm256_min_ps(_mm256_min_ps(m[0], m[1]), _mm256_min_ps(m[2], m[3]));
    let m1 = _mm_min_ps(_mm256_castps256_ps128(m1), _mm256_extractf128_ps::<1>(m1));
    let m1 = _mm_min_ps(m1, _mm_movehl_ps(m1, m1));
    let k_min = _mm_cvtss_f32(_mm_min_ss(m1, _mm_shuffle_ps::<1>(m1, m1)));
    if !k_min.is_finite() {
        return None;
    }
    // Candidates: key <= k_min + T, the sum in f64 rounded up to f32.
    let t = k_min as f64 + slack;
    let mut t32 = t as f32;
    if (t32 as f64) < t {
        t32 = t32.next_up();
    }
    let tv = _mm256_set1_ps(t32);
    let mut best = (0usize, f64::INFINITY);
    let mut o = 0;
    while o < body {
        // SAFETY: keys 0..body were stored above (aligned: the scratch is
        // 64-byte aligned, o a multiple of 8).
        let mut c = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_load_ps(sp.add(o)), tv)) as u32;
        while c != 0 {
            let i = o + c.trailing_zeros() as usize;
            let e = exact_at(w, q, i);
            if e < best.1 {
                best = (i, e);
            }
            c &= c - 1;
        }
        o += 8;
    }
    Some(scalar(*w, q, body, best))
}

/// The body of [`argmin_sq_dist_ties_dot`]; `None` when no key is finite.
///
/// # Safety
/// AVX-512F; every array has length `n` with `16 <= n - n % 16 <=
/// SCRATCH_KEYS`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_ties_dot(w: &Weights<'_>, s: &Weights32<'_>, norms: &[f32], q: [f64; 4], slack: f64) -> Option<(usize, f64)> {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    debug_assert!((16..=SCRATCH_KEYS).contains(&body));
    // -2 q, rounded to f32 (the doubling is exact).
    let m2q = q.map(|c| _mm512_set1_ps(-2.0 * c as f32));
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let key = |o: usize| {
        // SAFETY: callers keep o + 16 <= body <= n, every array's length;
        // the scratch holds SCRATCH_KEYS >= body keys.
        let k = _mm512_fmadd_ps(
            _mm512_loadu_ps(s.w.as_ptr().add(o)),
            m2q[3],
            _mm512_fmadd_ps(
                _mm512_loadu_ps(s.z.as_ptr().add(o)),
                m2q[2],
                _mm512_fmadd_ps(
                    _mm512_loadu_ps(s.y.as_ptr().add(o)),
                    m2q[1],
                    _mm512_fmadd_ps(_mm512_loadu_ps(s.x.as_ptr().add(o)), m2q[0], _mm512_loadu_ps(norms.as_ptr().add(o))),
                ),
            ),
        );
        _mm512_store_ps(sp.add(o), k);
        k
    };
    // min_ps gives its second operand when either is NaN: NaN keys
    // (padding) never lower a minimum. Four running minima, because
    // min_ps takes four cycles and one chain would be the loop's bound.
    let mut m = [_mm512_set1_ps(f32::INFINITY); 4];
    let mut o = 0;
    while o + 64 <= body {
        for (j, mj) in m.iter_mut().enumerate() {
            *mj = _mm512_min_ps(key(o + 16 * j), *mj);
        }
        o += 64;
    }
    while o < body {
        m[0] = _mm512_min_ps(key(o), m[0]);
        o += 16;
    }
    let m1 = _mm512_min_ps(_mm512_min_ps(m[0], m[1]), _mm512_min_ps(m[2], m[3]));
    let k_min = _mm512_reduce_min_ps(m1);
    if !k_min.is_finite() {
        return None;
    }
    // Candidates: key <= k_min + T, the sum in f64 rounded up to f32.
    let t = k_min as f64 + slack;
    let mut t32 = t as f32;
    if (t32 as f64) < t {
        t32 = t32.next_up();
    }
    let tv = _mm512_set1_ps(t32);
    // Each block's candidate lanes, one mask store per block (no branch,
    // no count), the last group of 16 masks zeroed first so that it can be
    // read whole; then the exact distances of the candidate halves only.
    let mut masks = MaybeUninit::<BlockMasks>::uninit();
    let mp = masks.as_mut_ptr().cast::<u16>();
    let blocks = body / 16;
    // SAFETY: blocks <= SCRATCH_KEYS / 16, a multiple of 16, so the last
    // group starts at or below SCRATCH_KEYS / 16 - 16.
    _mm256_store_si256(mp.add((blocks - 1) / 16 * 16).cast(), _mm256_setzero_si256());
    let mut o = 0;
    while o < body {
        let c = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(_mm512_load_ps(sp.add(o)), tv);
        // SAFETY: o / 16 < blocks.
        mp.add(o / 16).write(c);
        o += 16;
    }
    // SAFETY: masks 0..blocks were written above, the rest of their group
    // zeroed; body = 16 * blocks <= n.
    Some(verify_masked(w, q, &*masks.as_ptr(), blocks))
}

/// Per block of 16 nodes, the lanes a screen kept as candidates.
#[repr(C, align(64))]
struct BlockMasks([u16; SCRATCH_KEYS / 16]);

/// The exact winner among the candidate lanes of `masks` (blocks
/// `0..blocks`; the rest of the last group of 16 masks zero), kept as the
/// f64 kernel keeps them (lane-wise best, then lowest index), then the
/// scalar tail from `16 * blocks`. Only the halves of a block (8 nodes,
/// one f64 vector) that hold a candidate are measured: about 8 halves per
/// presentation in training with learning rate 1, against 14 for whole
/// blocks. The halves are found from bitmaps (one bit per block for its
/// low and for its high half) built 16 blocks at a time, so there is no
/// branch per block.
///
/// # Safety
/// AVX-512F; `16 * blocks <= n`, `blocks <= SCRATCH_KEYS / 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn verify_masked(w: &Weights<'_>, q: [f64; 4], masks: &BlockMasks, blocks: usize) -> (usize, f64) {
    use std::arch::x86_64::*;
    const WORDS: usize = SCRATCH_KEYS / 16 / 64;
    let (mut lo, mut hi) = ([0u64; WORDS], [0u64; WORDS]);
    let groups = blocks.div_ceil(16);
    let (low8, high8) = (_mm512_set1_epi32(0x00FF), _mm512_set1_epi32(0xFF00));
    for g in 0..groups {
        // SAFETY: group g < groups lies inside the masks (written or
        // zeroed by the caller); 32-byte aligned (64-byte struct, 32-byte
        // groups).
        let v = _mm512_cvtepu16_epi32(_mm256_load_si256(masks.0.as_ptr().add(16 * g).cast()));
        lo[g / 4] |= u64::from(_mm512_test_epi32_mask(v, low8)) << (16 * (g % 4));
        hi[g / 4] |= u64::from(_mm512_test_epi32_mask(v, high8)) << (16 * (g % 4));
    }
    let qv = q.map(|c| _mm512_set1_pd(c));
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(-1);
    // Low halves into (b0, i0), high halves into (b1, i1), each in
    // increasing node order: lane-wise the smallest distance, then the
    // lowest index.
    let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
    for word in 0..groups.div_ceil(4) {
        let mut bits = lo[word];
        while bits != 0 {
            let b = 64 * word + bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let o = 16 * b;
            // SAFETY: o + 8 <= 16 * blocks <= n (the caller's promise).
            fold8(&mut b0, &mut i0, exact8(w, qv, o), masks.0[b] as u8, o);
        }
        let mut bits = hi[word];
        while bits != 0 {
            let b = 64 * word + bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let o = 16 * b + 8;
            // SAFETY: as above.
            fold8(&mut b1, &mut i1, exact8(w, qv, o), (masks.0[b] >> 8) as u8, o);
        }
    }
    scalar(*w, q, 16 * blocks, merge_two_avx512(b0, b1, i0, i1))
}

/// Exact f64 squared distances from `q` (broadcast in `qv`) to nodes
/// `o..o + 8`, in the scalar loop's order of operations (no fused
/// multiply-add), so bit for bit its distances.
///
/// # Safety
/// AVX-512F; `o + 8` at most every column's length.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn exact8(w: &Weights<'_>, qv: [std::arch::x86_64::__m512d; 4], o: usize) -> std::arch::x86_64::__m512d {
    use std::arch::x86_64::*;
    let dx = _mm512_sub_pd(_mm512_loadu_pd(w.x.as_ptr().add(o)), qv[0]);
    let dy = _mm512_sub_pd(_mm512_loadu_pd(w.y.as_ptr().add(o)), qv[1]);
    let dz = _mm512_sub_pd(_mm512_loadu_pd(w.z.as_ptr().add(o)), qv[2]);
    let dw = _mm512_sub_pd(_mm512_loadu_pd(w.w.as_ptr().add(o)), qv[3]);
    _mm512_add_pd(_mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz)), _mm512_mul_pd(dw, dw))
}

/// Folds the lanes `mask` of `d` (nodes `o..o + 8`) into a lane-wise
/// `(best, index)` accumulator: only a strictly smaller distance replaces,
/// so with nodes folded in increasing order ties keep the lower index.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn fold8(
    best: &mut std::arch::x86_64::__m512d,
    index: &mut std::arch::x86_64::__m512i,
    d: std::arch::x86_64::__m512d,
    mask: u8,
    o: usize,
) {
    use std::arch::x86_64::*;
    let lt = _mm512_mask_cmp_pd_mask::<_CMP_LT_OQ>(mask, d, *best);
    *best = _mm512_mask_blend_pd(lt, *best, d);
    *index = _mm512_mask_blend_epi64(lt, *index, _mm512_add_epi64(_mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0), _mm512_set1_epi64(o as i64)));
}

/// Two lane-wise (distance, index) accumulators to one answer: the
/// smallest distance, then the lowest index; `(0, inf)` if none is set.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_two_avx512(
    b0: std::arch::x86_64::__m512d,
    b1: std::arch::x86_64::__m512d,
    i0: std::arch::x86_64::__m512i,
    i1: std::arch::x86_64::__m512i,
) -> (usize, f64) {
    use std::arch::x86_64::*;
    // Lane by lane: smaller distance, then lower index (-1: unset).
    let lt = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(b1, b0);
    let eq =
        _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b1, b0) & _mm512_cmplt_epi64_mask(i1, i0) & _mm512_cmpge_epi64_mask(i1, _mm512_setzero_si512());
    let take1 = lt | eq;
    let b = _mm512_mask_blend_pd(take1, b0, b1);
    let i = _mm512_mask_blend_epi64(take1, i0, i1);
    // Across lanes: the minimum, then the lowest index holding it.
    let min = _mm512_reduce_min_pd(b);
    if min < f64::INFINITY {
        let at = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b, _mm512_set1_pd(min));
        (_mm512_mask_reduce_min_epi64(at, i) as usize, min)
    } else {
        (0, f64::INFINITY)
    }
}

/// The squared norms of the weights rounded to f32
/// (`fl32(x^2 + y^2 + z^2 + w^2)`, the sum in f64), for
/// [`winner_dot_screened`]; padding (any non-finite node) gets +inf.
pub fn norms32(w: Weights<'_>) -> Vec<f32> {
    (0..w.x.len())
        .map(|i| {
            let n = w.x[i] * w.x[i] + w.y[i] * w.y[i] + w.z[i] * w.z[i] + w.w[i] * w.w[i];
            if n.is_finite() {
                n as f32
            } else {
                f32::INFINITY
            }
        })
        .collect()
}

/// The winner of `q` (or, with `nearest`, of whichever of `q` and `-q` is
/// nearer; ties keep `q`) as `(index, exact f64 distance, flipped)`, bit
/// for bit what [`argmin_sq_dist`] gives for `q` and then for `-q`, in
/// **one** screening pass.
///
/// The screen uses `|w|^2 + |q|^2 - 2 w.q` (with `|w.q|` for `nearest`,
/// which is the smaller of both signs' distances) in f32 instead of the
/// sum of squared differences: four fused multiply-adds per node instead
/// of eight operations per sign. Error bound, as in [`screen_slack`] (`u =
/// 2^-24`, `M` bounding every component): `norms` are within `4uM^2`,
/// `fl32(|q|^2)` within `4uM^2`, the rounded inputs change each product
/// by at most `(2u + u^2) M^2` and the fused chain rounds three times on
/// partial sums of at most `4M^2` (so `2 w.q` is within `2 * 24 uM^2`),
/// the addition `|w|^2 + |q|^2` rounds by at most `8uM^2` and the last
/// fused step by `16uM^2`: in all `80 uM^2 + O(u^2 M^2)`, so the slack `T =
/// 2048 uM^2` of [`screen_slack`] still exceeds twice the error more than
/// twelvefold. Values below 0 are raised to 0 (the exact distance is never
/// negative, so this only shrinks the error) and NaN (padding) stays NaN,
/// above every key. Candidates are measured exactly for both signs and
/// chosen as the two separate searches would.
///
/// Falls back to two [`argmin_sq_dist_screened`] calls where the screen
/// cannot be trusted or this kernel has no such code (`kernel` other than
/// [`Kernel::Avx512F32`]).
///
/// # Panics
/// If the arrays differ in length.
pub fn winner_dot_screened(
    kernel: Kernel,
    w: Weights<'_>,
    s: Weights32<'_>,
    norms: &[f32],
    q: [f64; 4],
    nearest: bool,
) -> (usize, f64, bool) {
    let kernel = kernel.runnable();
    let n = w.x.len();
    assert!(norms.len() == n && s.x.len() == n, "norms or f32 weights differ in length from the weights");
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx512F32 {
        if let Some(slack) = screen_slack(s.max_abs, q) {
            // SAFETY: AVX-512F is present (`runnable()` above); lengths
            // checked above.
            if let Some(r) = unsafe { avx512_dot(&w, &s, norms, q, slack, nearest) } {
                return r;
            }
        }
    }
    let (i, d) = argmin_sq_dist_screened(kernel, w, Some(s), q);
    if !nearest {
        return (i, d, false);
    }
    let (j, e) = argmin_sq_dist_screened(kernel, w, Some(s), [-q[0], -q[1], -q[2], -q[3]]);
    if e < d {
        (j, e, true)
    } else {
        (i, d, false)
    }
}

/// The body of [`winner_dot_screened`] on AVX-512: `None` when the map is
/// too large for the keys or every key is infinite/NaN (the caller then
/// searches without the screen).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_dot(
    w: &Weights<'_>,
    s: &Weights32<'_>,
    norms: &[f32],
    q: [f64; 4],
    slack: f64,
    nearest: bool,
) -> Option<(usize, f64, bool)> {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    if body == 0 {
        return None;
    }
    let bits = key_bits(body);
    if bits > KEY_BITS_MAX {
        return None;
    }
    let mask = (1u32 << bits) - 1;
    let t32 = slack32(slack);
    let q32 = [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32];
    let qq = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) as f32;
    let (qx, qy, qz, qw) = (_mm512_set1_ps(q32[0]), _mm512_set1_ps(q32[1]), _mm512_set1_ps(q32[2]), _mm512_set1_ps(q32[3]));
    let qqv = _mm512_set1_ps(qq);
    let minus2 = _mm512_set1_ps(-2.0);
    let zero = _mm512_setzero_ps();
    let abs_mask = _mm512_set1_epi32(0x7FFF_FFFF);
    let keep = _mm512_set1_epi32(!mask as i32);
    let key = |o: usize, idx: __m512i| {
        // SAFETY: callers keep o + 16 <= body <= n = every array's length.
        let dot = _mm512_fmadd_ps(
            _mm512_loadu_ps(s.x.as_ptr().add(o)),
            qx,
            _mm512_fmadd_ps(
                _mm512_loadu_ps(s.y.as_ptr().add(o)),
                qy,
                _mm512_fmadd_ps(_mm512_loadu_ps(s.z.as_ptr().add(o)), qz, _mm512_mul_ps(_mm512_loadu_ps(s.w.as_ptr().add(o)), qw)),
            ),
        );
        let dot = if nearest { _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(dot), abs_mask)) } else { dot };
        let nq = _mm512_add_ps(_mm512_loadu_ps(norms.as_ptr().add(o)), qqv);
        // max(0, v): NaN (padding) stays NaN, negatives become +0.
        let v = _mm512_max_ps(zero, _mm512_fmadd_ps(minus2, dot, nq));
        _mm512_ternarylogic_epi32::<0xEA>(_mm512_castps_si512(v), keep, idx)
    };
    let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let step = _mm512_set1_epi32(16);
    let mut idx = iota;
    let mut m1 = _mm512_set1_epi32(-1);
    let mut m2 = m1;
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<u32>();
    let keep_keys = body <= SCRATCH_KEYS;
    let mut o = 0;
    // Two copies of the loop, so the scratch test is not in the loop.
    if keep_keys {
        while o < body {
            let k = key(o, idx);
            _mm512_store_si512(sp.add(o).cast(), k);
            m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    } else {
        while o < body {
            let k = key(o, idx);
            m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    }
    let k_min = _mm512_reduce_min_epu32(m1);
    let tk = key_threshold(k_min, bits, t32)?;
    let tkv = _mm512_set1_epi32(tk as i32);
    let neg = [-q[0], -q[1], -q[2], -q[3]];
    // Best (distance, index) per sign over the candidates, in index order.
    let mut best_p = (0usize, f64::INFINITY);
    let mut best_n = (0usize, f64::INFINITY);
    let mut visit = |i: usize| {
        let d = exact_at(w, q, i);
        if d < best_p.1 {
            best_p = (i, d);
        }
        if nearest {
            let e = exact_at(w, neg, i);
            if e < best_n.1 {
                best_n = (i, e);
            }
        }
    };
    if _mm512_cmple_epu32_mask(m2, tkv) == 0 && _mm512_cmple_epu32_mask(m1, tkv).count_ones() == 1 {
        visit((k_min & mask) as usize);
    } else {
        let mut idx = iota;
        let mut o = 0;
        while o < body {
            let k = if keep_keys { _mm512_load_si512(sp.add(o).cast()) } else { key(o, idx) };
            let mut c = _mm512_cmple_epu32_mask(k, tkv) as u32;
            while c != 0 {
                visit(o + c.trailing_zeros() as usize);
                c &= c - 1;
            }
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    }
    // The unscreened tail (fewer than 16 nodes, higher indices) exactly.
    best_p = scalar(*w, q, body, best_p);
    if nearest {
        best_n = scalar(*w, neg, body, best_n);
        if best_n.1 < best_p.1 {
            return Some((best_n.0, best_n.1, true));
        }
    }
    Some((best_p.0, best_p.1, false))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four owned columns as the mutable slices `nudge_box` takes.
    fn cols<T>(w: &mut [Vec<T>; 4]) -> [&mut [T]; 4] {
        let [a, b, c, d] = w;
        [a.as_mut_slice(), b.as_mut_slice(), c.as_mut_slice(), d.as_mut_slice()]
    }

    /// Every `Kernel` value, those this CPU cannot run included.
    fn every_kernel() -> Vec<Kernel> {
        #[allow(unused_mut)]
        let mut v = vec![Kernel::Scalar];
        #[cfg(target_arch = "x86_64")]
        v.extend([Kernel::Avx2, Kernel::Avx2F32, Kernel::Avx512, Kernel::Avx512F32]);
        v
    }

    #[test]
    fn every_kernel_nudges_every_box_shape_as_the_scalar_loop() {
        // Rows of every length around the vector width (the AVX2 update
        // writes a row's last nodes as a block overlapping the one before),
        // strides below the row length and 0 (rows overlapping: each row's
        // update sees the rows before), several start offsets and rates.
        let n = 80;
        let mut seed = 3u64;
        let f = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut seed)).collect::<Vec<f64>>());
        let c = Cols::new(f);
        let norms = norms32(c.w());
        for k in Kernel::available() {
            for len in 1..=13 {
                for stride in 0..=14 {
                    for rows in 1..=4 {
                        for start in [0, 1, 3, 5] {
                            for lr in [0.25, 1.0] {
                                let run = |k: Kernel| {
                                    let (mut w, mut s, mut nm) = (c.f.clone(), c.s.clone(), norms.clone());
                                    nudge_box(k, cols(&mut w), cols(&mut s), &mut nm, [0.1, -0.2, 0.3, 0.9], lr, start, stride, rows, len);
                                    (
                                        w.map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()),
                                        s,
                                        nm.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                                    )
                                };
                                assert!(
                                    run(k) == run(Kernel::Scalar),
                                    "{} len {len} stride {stride} rows {rows} start {start} lr {lr}",
                                    k.name()
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_kernel_this_cpu_lacks_runs_as_scalar_with_the_same_answers() {
        // A caller can build any `Kernel`; one this CPU lacks must not run
        // its instructions (undefined behaviour, SIGILL in practice) but
        // fall back to the scalar loops. On a CPU with every feature this
        // checks that `runnable` keeps them all.
        let n = 203;
        let mut seed = 11u64;
        let f = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut seed)).collect::<Vec<f64>>());
        let c = Cols::new(f);
        let norms = norms32(c.w());
        let avail = Kernel::available();
        for k in every_kernel() {
            assert_eq!(k.runnable() == k, avail.contains(&k), "{}", k.name());
            for t in 0..20 {
                let q = [lcg(&mut seed), lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)];
                let want = argmin_sq_dist(Kernel::Scalar, c.w(), q);
                let bits = |r: (usize, f64)| (r.0, r.1.to_bits());
                assert_eq!(bits(argmin_sq_dist_screened(k, c.w(), Some(c.s()), q)), bits(want), "{} {t}", k.name());
                assert_eq!(bits(argmin_sq_dist_screened_ties(k, c.w(), Some(c.s()), q)), bits(want), "{} {t}", k.name());
                assert_eq!(bits(argmin_sq_dist_ties_dot(k, c.w(), c.s(), Norms32(&norms), q)), bits(want), "{} {t}", k.name());
                let (i, d, _) = winner_dot_screened(k, c.w(), c.s(), &norms, q, false);
                assert_eq!((i, d.to_bits()), bits(want), "{} {t}", k.name());
            }
            // The box update moves the same weights, bit for bit.
            let (mut w0, mut w1) = (c.f.clone(), c.f.clone());
            let (mut s0, mut s1) = (c.s.clone(), c.s.clone());
            let (mut n0, mut n1) = (norms.clone(), norms.clone());
            nudge_box(Kernel::Scalar, cols(&mut w0), cols(&mut s0), &mut n0, [0.1, -0.2, 0.3, 0.9], 0.25, 3, 20, 9, 11);
            nudge_box(k, cols(&mut w1), cols(&mut s1), &mut n1, [0.1, -0.2, 0.3, 0.9], 0.25, 3, 20, 9, 11);
            assert!(w0.iter().zip(&w1).all(|(a, b)| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())), "{}", k.name());
            assert_eq!(s0, s1, "{}", k.name());
        }
    }

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    /// Owned f64 columns and their f32 copies, as `Som` keeps them.
    struct Cols {
        f: [Vec<f64>; 4],
        s: [Vec<f32>; 4],
        max_abs: f64,
    }

    impl Cols {
        fn new(f: [Vec<f64>; 4]) -> Cols {
            let s = [0, 1, 2, 3].map(|k| f[k].iter().map(|&v| v as f32).collect());
            let max_abs = f.iter().map(|c| max_abs_finite(c)).fold(0.0, f64::max);
            Cols { f, s, max_abs }
        }
        fn w(&self) -> Weights<'_> {
            Weights { x: &self.f[0], y: &self.f[1], z: &self.f[2], w: &self.f[3] }
        }
        fn s(&self) -> Weights32<'_> {
            Weights32 { x: &self.s[0], y: &self.s[1], z: &self.s[2], w: &self.s[3], max_abs: self.max_abs }
        }
        /// Every kernel, with and without f32 copies, against the scalar one.
        fn check(&self, q: [f64; 4], what: &str) {
            let want = argmin_sq_dist(Kernel::Scalar, self.w(), q);
            for k in Kernel::available() {
                let got = argmin_sq_dist_screened(k, self.w(), Some(self.s()), q);
                assert_eq!(
                    (got.0, got.1.to_bits()),
                    (want.0, want.1.to_bits()),
                    "kernel {} n {} {what} q {q:?}",
                    k.name(),
                    self.f[0].len()
                );
                assert_eq!(argmin_sq_dist(k, self.w(), q).1.to_bits(), want.1.to_bits());
                assert_eq!(argmin_sq_dist(k, self.w(), q).0, want.0);
                let tied = argmin_sq_dist_screened_ties(k, self.w(), Some(self.s()), q);
                assert_eq!((tied.0, tied.1.to_bits()), (want.0, want.1.to_bits()), "ties variant, kernel {} {what}", k.name());
                // The dot-product screen, with the norms as the training
                // keeps them and, as another value within the bound of
                // `Norms32`, the f64 norm rounded.
                let n = self.f[0].len();
                let plain: Vec<f32> = (0..n).map(|i| norm32([0, 1, 2, 3].map(|c| self.s[c][i]))).collect();
                let rounded: Vec<f32> =
                    (0..n).map(|i| [0, 1, 2, 3].iter().map(|&c| self.f[c][i] * self.f[c][i]).sum::<f64>() as f32).collect();
                for norms in [&plain, &rounded] {
                    let dot = argmin_sq_dist_ties_dot(k, self.w(), self.s(), Norms32(norms), q);
                    assert_eq!((dot.0, dot.1.to_bits()), (want.0, want.1.to_bits()), "dot ties variant, kernel {} {what}", k.name());
                }
            }
        }
    }

    const SIZES: [usize; 22] = [0, 1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 100, 900, 1001, 1024, 1040, 2100, 10000];

    #[test]
    fn screen_constants_are_what_they_say() {
        assert_eq!(SCREEN_LIMIT, 2f64.powi(60));
        assert_eq!(SCREEN_M_FLOOR, 2f64.powi(-40));
        assert_eq!(SCREEN_T_PER_M2, 2048.0 * 2f64.powi(-24));
        assert_eq!(SCREEN_ROUND_UP, 1.0 + 2f64.powi(-20));
        assert_eq!(BLOCK % 16, 0);
    }

    #[test]
    fn every_kernel_gives_the_same_answer() {
        let mut s = 7u64;
        for scale in [1.0, 1e-3, 10.0] {
            for n in SIZES {
                let reps = if n >= 2000 { 10 } else { 50 };
                let c = Cols::new([0, 1, 2, 3].map(|_| (0..n).map(|_| scale * lcg(&mut s)).collect()));
                for _ in 0..reps {
                    let q = [0, 1, 2, 3].map(|_| scale * lcg(&mut s));
                    c.check(q, "random");
                    // A query on a weight: distance exactly 0 there.
                    if n > 0 {
                        let i = ((lcg(&mut s) + 0.5) * n as f64) as usize % n;
                        c.check([c.f[0][i], c.f[1][i], c.f[2][i], c.f[3][i]], "on a weight");
                    }
                }
            }
        }
    }

    #[test]
    fn near_ties_are_resolved_exactly() {
        // Many weights at almost the same distance from q, differing in the
        // last bits, so that f32 cannot tell them apart: the f64 answer must
        // still come out, index and distance.
        let mut s = 11u64;
        for scale in [1.0, 1e-3, 10.0] {
            for n in SIZES {
                let reps = if n >= 2000 { 4 } else { 20 };
                for _ in 0..reps {
                    let q = [0, 1, 2, 3].map(|_| scale * lcg(&mut s));
                    // Radii far below |q| make the f32 error (~u |q|^2)
                    // swamp the differences between the distances.
                    let r = scale * [1e-1, 1e-2, 1e-3, 1e-4][(s >> 40) as usize % 4] * (1.0 + lcg(&mut s).abs());
                    let base = [0, 1, 2, 3].map(|_| lcg(&mut s));
                    let norm = base.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-9);
                    let mut f: [Vec<f64>; 4] = Default::default();
                    for i in 0..n {
                        let mode = i % 4;
                        for k in 0..4 {
                            let v = match mode {
                                // The same point, nudged by a few ulps.
                                0 | 1 => {
                                    let p = q[k] + r * base[k] / norm;
                                    let ulps = (lcg(&mut s) * 8.0) as i64;
                                    f64::from_bits((p.to_bits() as i64 + ulps) as u64)
                                }
                                // Another point on the sphere of radius r.
                                2 => q[k] + r * if k == i % 4 { 1.0 } else { 0.0 },
                                // Farther away, by a hair.
                                _ => q[k] + r * (1.0 + 1e-12) * base[k] / norm,
                            };
                            f[k].push(v);
                        }
                    }
                    c_check_with_duplicates(f, q, &mut s);
                }
            }
        }
    }

    /// Checks `f` as given and with exact duplicates of a random subset.
    fn c_check_with_duplicates(mut f: [Vec<f64>; 4], q: [f64; 4], s: &mut u64) {
        Cols::new(f.clone()).check(q, "near ties");
        let n = f[0].len();
        if n >= 2 {
            for _ in 0..n / 3 + 1 {
                let a = ((lcg(s) + 0.5) * n as f64) as usize % n;
                let b = ((lcg(s) + 0.5) * n as f64) as usize % n;
                for c in f.iter_mut() {
                    c[b] = c[a];
                }
            }
            Cols::new(f).check(q, "duplicated near ties");
        }
    }

    #[test]
    fn maps_beyond_the_key_range_use_the_blocked_screen() {
        // 2^16 + a bit nodes: more index bits than a key holds, so the f32
        // kernels take their blocked path; random, near-tied and duplicated.
        let mut s = 13u64;
        let n = (1 << 16) + 37;
        let mut f: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut s)).collect());
        let q = [0.1, -0.2, 0.05, 0.3];
        for i in (0..n).step_by(97) {
            for k in 0..4 {
                f[k][i] = q[k] + 1e-3 * if k == i % 4 { 1.0 } else { 0.0 };
            }
        }
        for col in f.iter_mut() {
            col[n - 1] = col[5000];
        }
        let c = Cols::new(f);
        assert!(key_bits(n - n % 16) > KEY_BITS_MAX);
        c.check(q, "blocked near ties");
        for _ in 0..10 {
            c.check([0, 1, 2, 3].map(|_| lcg(&mut s)), "blocked random");
        }
    }

    #[test]
    fn twins_that_f32_cannot_tell_apart() {
        // Two weights with the same f32 copy, the later one a few f64 ulps
        // nearer to q, everything else far: the f32 minimum points at the
        // earlier twin, the answer is the later one. Twins in the same SIMD
        // lane (indices 8 or 16 apart, or more) and in different lanes.
        let mut s = 19u64;
        for n in [24usize, 32, 48, 100, 1000, 5000] {
            for gap in [1usize, 8, 16, 32, 48, 13] {
                for first in [0usize, 3, 7, 15] {
                    let (a, b) = (first, first + gap);
                    if b >= n {
                        continue;
                    }
                    // q on a 2^-20 grid, offsets exact: the twins' f64
                    // differences and f32 roundings are exact or known.
                    let q = [0, 1, 2, 3].map(|_| (lcg(&mut s) * 1048576.0).round() / 1048576.0);
                    let mut f: [Vec<f64>; 4] = [0, 1, 2, 3].map(|k| (0..n).map(|_| q[k] + 3.0 + lcg(&mut s)).collect());
                    for k in 0..4 {
                        let delta = 0.25 * (k as f64 - 1.5);
                        f[k][a] = q[k] + delta;
                        f[k][b] = q[k] + delta * (1.0 - 2f64.powi(-45));
                    }
                    let c = Cols::new(f);
                    assert_eq!(c.s[0][a], c.s[0][b]);
                    let want = argmin_sq_dist(Kernel::Scalar, c.w(), q);
                    assert_eq!(want.0, b, "the later twin is nearer");
                    c.check(q, "twins");
                    // And the mirror: the earlier twin nearer wins on its own.
                    let mut f = c.f.clone();
                    for col in f.iter_mut() {
                        col.swap(a, b);
                    }
                    Cols::new(f).check(q, "twins swapped");
                }
            }
        }
    }

    #[test]
    fn keys_order_like_distances() {
        // The key threshold covers every f32 distance within T of the
        // smallest, whatever the index bits and magnitudes.
        let mut s = 17u64;
        for bits in 1..=KEY_BITS_MAX {
            let mask = (1u32 << bits) - 1;
            for _ in 0..3000 {
                let m32 = ((lcg(&mut s) + 0.5) * 10f64.powi((lcg(&mut s) * 70.0) as i32)) as f32;
                let slack = (lcg(&mut s) + 0.5) * 10f64.powi((lcg(&mut s) * 60.0) as i32) + 2f64.powi(-93);
                let idx = ((lcg(&mut s) + 0.5) * mask as f64) as u32 & mask;
                let k_min = (m32.to_bits() & !mask) | idx;
                let tk = key_threshold(k_min, bits, slack32(slack)).unwrap();
                let top = (m32 as f64 + slack) as f32;
                for d in [m32, top, top.next_down(), top.next_up(), m32.next_up()] {
                    if d >= m32 && (d as f64) <= m32 as f64 + slack {
                        assert!((d.to_bits() & !mask) | mask <= tk, "bits {bits} m {m32} slack {slack}");
                    }
                }
                assert!(k_min <= tk);
            }
        }
        assert_eq!(key_threshold(f32::INFINITY.to_bits(), 4, 1.0), None);
        assert_eq!(key_threshold(f32::NAN.to_bits(), 4, 1.0), None);
    }

    #[test]
    fn ties_go_to_the_lowest_index_in_every_kernel() {
        // Duplicated weights in different lanes and in the scalar tail.
        for n in [5usize, 12, 19, 40, 100, 1030] {
            let x: Vec<f64> = (0..n).map(|i| if i % 3 == 1 { 0.0 } else { 1.0 }).collect();
            let zeros = vec![0.0; n];
            let c = Cols::new([x, zeros.clone(), zeros.clone(), zeros]);
            for k in Kernel::available() {
                let got = argmin_sq_dist_screened(k, c.w(), Some(c.s()), [0.0; 4]);
                assert_eq!(got, (1, 0.0), "kernel {}", k.name());
            }
            c.check([0.3, 0.0, 0.0, 0.0], "ties off the weights");
        }
    }

    #[test]
    fn padding_huge_tiny_and_non_finite_values() {
        let mut s = 3u64;
        for n in [1usize, 16, 33, 112, 1100] {
            let base: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut s)).collect());
            // Padded like `Som` does: +inf past the real nodes.
            let padded = base.clone().map(|mut c| {
                c.resize(n.div_ceil(16) * 16 + 16, f64::INFINITY);
                c
            });
            let scaled = |k: f64| base.clone().map(|c| c.into_iter().map(|v| v * k).collect::<Vec<_>>());
            let sets = [padded, scaled(1e18), scaled(1e30), scaled(1e200), scaled(1e-20), scaled(1e-39), scaled(1e-300), scaled(1e-310)];
            let queries = [
                [0.1, -0.2, 0.3, 0.05],
                [f64::NAN, 0.0, 0.0, 0.0],
                [0.0, f64::INFINITY, 0.0, 0.0],
                [0.0, 0.0, f64::NEG_INFINITY, 0.0],
                [1e30, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 2e18],
                [1e-20, -1e-20, 0.0, 1e-39],
                [1e-310, 0.0, -1e-310, 0.0],
                [0.0; 4],
            ];
            for f in sets {
                let c = Cols::new(f);
                for q in queries {
                    c.check(q, "extreme");
                }
                for _ in 0..20 {
                    let i = ((lcg(&mut s) + 0.5) * n as f64) as usize % n;
                    c.check([c.f[0][i], c.f[1][i], c.f[2][i], c.f[3][i]], "extreme, on a weight");
                }
            }
            // All weights infinite, or NaN: nothing wins, (0, inf).
            for v in [f64::INFINITY, f64::NAN] {
                let c = Cols::new([0, 1, 2, 3].map(|_| vec![v; n]));
                c.check([0.0; 4], "all non-finite");
            }
        }
    }

    #[test]
    fn nudge_box_moves_exactly_the_box_in_every_kernel() {
        // Boxes of every width (1 to 37, across 16-lane blocks) at every
        // offset; lanes outside the box must keep their bits and the f32
        // copies must be the rounded f64 values.
        let mut s = 11u64;
        let n = 64;
        for len in 1..=37usize {
            for rows in [1usize, 2, 3] {
                let stride = len + (len % 5);
                for start in 0..n {
                    if start + (rows - 1) * stride + len > n {
                        break;
                    }
                    let init: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut s)).collect());
                    let x = [0, 1, 2, 3].map(|_| lcg(&mut s));
                    let lr = [1.0, 0.5, 0.02, 0.37][len % 4];
                    let mut want = init.clone();
                    for (c, col) in want.iter_mut().enumerate() {
                        for r in 0..rows {
                            for v in &mut col[start + r * stride..start + r * stride + len] {
                                *v = if lr == 1.0 { x[c] } else { *v + lr * (x[c] - *v) };
                            }
                        }
                    }
                    for k in Kernel::available() {
                        let mut w: [Column<f64>; 4] = init.clone().map(|v| Column::padded(v, n, 0.0));
                        let mut f: [Column<f32>; 4] = init.clone().map(|v| Column::padded(v.iter().map(|&c| c as f32), n, 0.0));
                        let [w0, w1, w2, w3] = &mut w;
                        let [f0, f1, f2, f3] = &mut f;
                        let mut norms = vec![-1.0f32; n];
                        nudge_box(
                            k,
                            [&mut w0[..], &mut w1[..], &mut w2[..], &mut w3[..]],
                            [&mut f0[..], &mut f1[..], &mut f2[..], &mut f3[..]],
                            &mut norms,
                            x,
                            lr,
                            start,
                            stride,
                            rows,
                            len,
                        );
                        for c in 0..4 {
                            let got: Vec<u64> = w[c].iter().map(|v| v.to_bits()).collect();
                            let exp: Vec<u64> = want[c].iter().map(|v| v.to_bits()).collect();
                            assert_eq!(got, exp, "kernel {} len {len} rows {rows} start {start}", k.name());
                            assert!(w[c].iter().zip(f[c].iter()).all(|(a, b)| (*a as f32).to_bits() == b.to_bits()));
                        }
                        // Norms: inside the box, within `Norms32`'s bound
                        // of the f64 norm (M = 1 here); untouched outside.
                        for (i, &v) in norms.iter().enumerate() {
                            let inside = i >= start && (i - start) % stride < len && (i - start) / stride < rows;
                            if inside {
                                let exact: f64 = (0..4).map(|c| w[c][i] * w[c][i]).sum();
                                assert!((v as f64 - exact).abs() <= 24.0 * 2f64.powi(-24), "kernel {} node {i}: {v} vs {exact}", k.name());
                            } else {
                                assert_eq!(v, -1.0, "kernel {} node {i} outside the box", k.name());
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "reaches past")]
    fn nudge_box_outside_the_columns_panics() {
        let mut w = [0, 1, 2, 3].map(|_| vec![0.0f64; 16]);
        let mut f = [0, 1, 2, 3].map(|_| vec![0.0f32; 16]);
        let [w0, w1, w2, w3] = &mut w;
        let [f0, f1, f2, f3] = &mut f;
        nudge_box(Kernel::Scalar, [w0, w1, w2, w3], [f0, f1, f2, f3], &mut [0.0; 16], [0.0; 4], 0.5, 10, 4, 2, 3);
    }

    #[test]
    fn the_error_bound_holds_with_room_to_spare() {
        // The bound E = 129 u M^2 of `screen_slack`, checked on the worst
        // random cases: observed |d32 - d64| stays well inside it.
        let mut s = 5u64;
        let u = 2f64.powi(-24);
        let mut worst = 0.0f64;
        for scale in [1.0, 1e-3, 10.0, 1e12] {
            for _ in 0..200_000 {
                let w = [0, 1, 2, 3].map(|_| 2.0 * scale * lcg(&mut s));
                let q = [0, 1, 2, 3].map(|_| 2.0 * scale * lcg(&mut s));
                let m = w.iter().chain(&q).fold(0.0f64, |a, v| a.max(v.abs()));
                let d64 = scalar(Weights { x: &[w[0]], y: &[w[1]], z: &[w[2]], w: &[w[3]] }, q, 0, (0, f64::INFINITY)).1;
                let t = [0, 1, 2, 3].map(|k| (w[k] as f32) - (q[k] as f32));
                let d32 = t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3];
                worst = worst.max((d32 as f64 - d64).abs() / (u * m * m));
                assert!(screen_slack(m, q).unwrap() >= 2.0 * 129.0 * u * m * m);
            }
        }
        eprintln!("worst observed |d32 - d64| = {worst:.2} u M^2 (bound 129)");
        assert!(worst < 129.0, "observed error {worst} u M^2");
        assert!(worst > 0.5, "the test should see some error ({worst})");
    }
}
