//! Aligned column storage for the map's weights.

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
