# jointsom: `make demo` and `make test` are the two commands; both set up
# .venv from nothing (python3 -m venv, pip, maturin) and build in release mode.

PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
DEPS   := $(VENV)/.deps-stamp
BENCH_DEPS := $(VENV)/.bench-stamp
BUILD  := $(VENV)/.build-stamp
# (The C library's crate is not part of the Python extension.)
RUST_SOURCES := $(shell find crates -path crates/jointsom-ffi -prune -o \( -name '*.rs' -o -name Cargo.toml \) -print) Cargo.toml pyproject.toml
CTARGET := $(or $(CARGO_TARGET_DIR),target)
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(abspath $(VENV))/bin:$(PATH)

.PHONY: demo test test-rust test-python test-blender bench build clean simd-levels mutants mutants-ci chromium ffi ffi-header test-ffi bench-c ik-example

# The whole-take workflow on the bundled take, then the paper's headline.
demo: $(BUILD)
	$(VPY) -m jointsom demo --out demo-output
	$(VPY) -m jointsom reproduce --reps 10

test: test-rust test-ffi test-python mutants-ci

test-rust:
	@if cargo fmt --version >/dev/null 2>&1; then cargo fmt --check || { echo "Rust code is not formatted: run cargo fmt (settings in rustfmt.toml)"; exit 1; }; \
	else echo "rustfmt is not installed: formatting not checked"; fi
	@if cargo clippy --version >/dev/null 2>&1; then cargo clippy --release --workspace --all-targets --quiet -- -D warnings || { echo "clippy found the problems above: fix them (or, for a deliberate exception, an #[allow] with a comment saying why)"; exit 1; }; \
	else echo "clippy is not installed: lints not checked"; fi
	cargo test -p jointsom-core --release
	@# The tests above ran at this CPU's best vector level; run the
	@# non-fuzz ones again at each lower level it has (JOINTSOM_SIMD sets
	@# the level of everything, read once per process).
	@cargo run -q --release -p jointsom-core --example simd_levels | sed '$$d' | while read level; do \
		echo "jointsom-core tests at $$level:"; \
		JOINTSOM_SIMD=$$level cargo test -q -p jointsom-core --release --lib --test one_pass --test properties --test edges --test skeleton || exit 1; \
	done

simd-levels:
	@echo "SIMD levels exercised: $$(cargo run -q --release -p jointsom-core --example simd_levels | tr ' ' '+' | paste -sd' ' -) (CPU: $$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), family $$(grep -m1 'cpu family' /proc/cpuinfo | cut -d: -f2 | tr -d ' '); avx512f: $$(grep -qw avx512f /proc/cpuinfo && echo yes || echo no))"

test-python: $(BUILD) chromium ffi
	JOINTSOM_REQUIRE_FFI=1 $(VPY) -m pytest -q

# The C API: target/release/libjointsom.{so,a}, and the C programs in
# $(CTARGET)/c (the header also compiled as C++).
ffi:
	cargo build --release -p jointsom-ffi
	$(MAKE) --no-print-directory -C examples/c

# Its Rust tests (the stale-header check among them), then the API from C.
test-ffi: ffi
	cargo test --release -p jointsom-ffi
	$(MAKE) --no-print-directory -C examples/c test

# After changing crates/jointsom-ffi/src/lib.rs or cbindgen.toml.
ffi-header:
	JOINTSOM_BLESS_HEADER=1 cargo test --release -p jointsom-ffi --test abi header

# One-quaternion call cost and batch rates of the C API on a learned joint.
bench-c: $(BUILD) ffi
	@mkdir -p $(CTARGET)/bench-c
	$(VPY) -m jointsom fit-skeleton ../shared/data/mocap/iclone-cmu/*.bvh -o $(CTARGET)/bench-c/cc.json -q
	$(VPY) -c "import glob, numpy as np; from jointsom.skeleton import SkeletonConstraint, read_take; m = SkeletonConstraint.load('$(CTARGET)/bench-c/cc.json'); np.savetxt('$(CTARGET)/bench-c/upperarm.txt', np.concatenate([m.rotations(read_take(p), 'CC_Base_L_Upperarm') for p in sorted(glob.glob('../shared/data/mocap/iclone-cmu/*.bvh'))]), fmt='%.17g')"
	$(CTARGET)/c/bench $(CTARGET)/bench-c/cc.json CC_Base_L_Upperarm $(CTARGET)/bench-c/upperarm.txt

# CCD reaching under the learned limits, in Python and in Rust (the same
# answers bit for bit).
ik-example: $(BUILD)
	$(VPY) examples/ik_reach.py --data ../shared/data --write-targets $(CTARGET)/ik
	cargo run -q --release -p jointsom-core --example ik_reach -- $(CTARGET)/ik/cc-targets.json
	cargo run -q --release -p jointsom-core --example ik_reach -- $(CTARGET)/ik/cmu-targets.json

# The Blender export checked by Blender itself: not in `make test`, since
# the bpy wheel is 374 MB, CPython 3.11 only, and pins numpy<2 (installed
# here without its dependencies; jointsom's numpy 2 works for the test).
test-blender: $(BUILD)
	$(VPY) -m pip install --quiet --no-deps "bpy==5.0.1"
	JOINTSOM_BLENDER=1 $(VPY) -m pytest tests/blender -q

# Debian's Chromium, for the test that renders the HTML report headless.
chromium:
	@command -v chromium >/dev/null 2>&1 || { echo "installing Debian's chromium (the HTML report test renders in it)"; \
		SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium >/dev/null; }

# Hand-chosen bugs, each applied to a copy of the tree (target/mutants):
# the tests named for each must fail (tools/mutants.toml, docs/testing.md).
mutants: $(BUILD)
	$(VPY) tools/mutants.py

# The cheap part (Python mutants, no Rust rebuild), for CI.
mutants-ci: $(BUILD)
	$(VPY) tools/mutants.py --ci

bench: $(BUILD) $(BENCH_DEPS)
	cargo bench -p jointsom-core --bench som
	$(VPY) benchmarks/bench_foundation.py --out benchmarks/results/foundation.md
	$(VPY) benchmarks/bench_performance.py --out benchmarks/results/performance.md
	$(VPY) benchmarks/bench_recorded_fit.py --out benchmarks/results/recorded-fit.md $(if $(wildcard ../shared/data/mocap),--data ../shared/data)
	$(if $(wildcard ../shared/data/mocap),$(VPY) benchmarks/bench_skeleton.py --data ../shared/data --out benchmarks/results/skeleton.md)
	$(if $(wildcard ../shared/data/mocap),$(MAKE) --no-print-directory bench-c)
	$(VPY) benchmarks/combine.py

build: $(BUILD)

$(VPY):
	$(PYTHON) -m venv $(VENV)

$(DEPS): requirements-dev.txt | $(VPY)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -r requirements-dev.txt
	touch $@

$(BENCH_DEPS): requirements-bench.txt $(DEPS)
	$(VPY) -m pip install --quiet -r requirements-bench.txt
	touch $@

$(BUILD): $(DEPS) $(RUST_SOURCES) $(shell find python -name '*.py')
	$(VENV)/bin/maturin develop --release --quiet
	touch $@

clean:
	rm -rf $(VENV) target
