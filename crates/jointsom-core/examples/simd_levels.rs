//! Prints the vector levels this CPU runs, lowest first, one a line.
//!
//! `make test` reruns the core's tests once per lower level with
//! `JOINTSOM_SIMD` set to it.

use jointsom_core::simd::Level;

fn main() {
    for level in Level::available() {
        println!("{}", level.name());
    }
}
