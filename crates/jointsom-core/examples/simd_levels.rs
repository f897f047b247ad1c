//! Prints the vector levels this CPU runs, one `LEVEL KERNEL` pair a line
//! (query level and the winner-search kernel of the same instruction set),
//! lowest first: `make test` runs the core's tests once per line.

use jointsom_core::kernels::Kernel;
use jointsom_core::simd::Level;

fn main() {
    let kernels = Kernel::available();
    for level in Level::available() {
        // The f32 screen where the instruction set has one (the default
        // there), else the scalar search.
        let want = match level {
            Level::Portable => "scalar",
            Level::Avx2 => "avx2-f32",
            Level::Avx512 => "avx512-f32",
        };
        let kernel = kernels.iter().find(|k| k.name() == want).map_or("scalar", |k| k.name());
        println!("{} {kernel}", level.name());
    }
}
