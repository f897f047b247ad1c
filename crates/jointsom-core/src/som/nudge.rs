//! The training update: a box of nodes moved towards a pattern, with their
//! f32 copies and norms, the same bits on every instruction set.

use super::winner::{norm32, Kernel};
use crate::simd::Level;

/// Moves a box of nodes towards `x` by `lr`: for each of `rows` runs of
/// `len` nodes starting at `start + r * stride`, and each of the four
/// columns, `w[i] += lr * (x_c - w[i])` (at `lr = 1`, `w[i] = x_c`
/// exactly) and `f[i] = w[i] as f32`; then
/// `norms[i]` becomes the squared norm of the f32 copies in f32 arithmetic
/// (see [`Norms32`](super::winner::Norms32) for what it promises). The weights' arithmetic is the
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
    match kernel.runnable().level() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `runnable()` keeps these only where AVX-512F is present;
        // the box was checked to lie inside every column.
        Level::Avx512 => unsafe { nudge_box_avx512(w, f, norms, x, lr, start, stride, rows, len) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX2.
        Level::Avx2 => unsafe { nudge_box_avx2(w, f, norms, x, lr, start, stride, rows, len) },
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
///
/// # Safety
/// The CPU supports AVX2. The nine slices have one length and the box (`rows`
/// runs of `len` nodes from `start`, `stride` apart) lies inside them, as
/// [`nudge_box`] checks.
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

/// # Safety
/// The CPU supports AVX-512F. The nine slices have one length and the box
/// lies inside them, as [`nudge_box`] checks.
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

/// # Safety
/// The CPU supports AVX-512F. The nine slices have one length and the box
/// lies inside them, as [`nudge_box`] checks.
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
