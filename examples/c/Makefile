# The C programs, built against include/jointsom.h and the library that
# `cargo build --release -p jointsom-ffi` makes, into $(TARGET)/c:
#
#   check_take         examples/c/check_take.c, linked with libjointsom.so
#   check_take_static  the same, linked with libjointsom.a
#   bench              examples/c/bench.c (the speed of the C API)
#   test_abi           crates/jointsom-ffi/tests/c/test_abi.c (the API from C)
#   answer_queries     crates/jointsom-ffi/tests/c/answer_queries.c (tests/unit/test_ffi.py)
#
# `make -C examples/c` builds them all and compiles the header as C++;
# `make -C examples/c test` runs test_abi on the fixtures.

ROOT   := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
TARGET ?= $(or $(CARGO_TARGET_DIR),$(ROOT)/target)
LIBDIR := $(abspath $(TARGET))/release
OUT    := $(abspath $(TARGET))/c
CC     ?= cc
CXX    ?= c++
CFLAGS ?= -O2
WARN   := -std=c11 -Wall -Wextra -Werror -pedantic -I$(ROOT)/include
SHARED := -L$(LIBDIR) -ljointsom -Wl,-rpath,$(LIBDIR) -lm
# What a Rust static library needs from the system (rustc --print native-static-libs).
STATIC := $(LIBDIR)/libjointsom.a -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc
HEADER := $(ROOT)/include/jointsom.h
TESTS  := $(ROOT)/crates/jointsom-ffi/tests/c

.PHONY: all test cxx-header
all: $(OUT)/check_take $(OUT)/check_take_static $(OUT)/bench $(OUT)/test_abi $(OUT)/answer_queries cxx-header

$(OUT):
	mkdir -p $@

$(OUT)/check_take: check_take.c $(HEADER) $(LIBDIR)/libjointsom.so | $(OUT)
	$(CC) $(CFLAGS) $(WARN) $< -o $@ $(SHARED)

$(OUT)/check_take_static: check_take.c $(HEADER) $(LIBDIR)/libjointsom.a | $(OUT)
	$(CC) $(CFLAGS) $(WARN) $< -o $@ $(STATIC)

$(OUT)/bench: bench.c $(HEADER) $(LIBDIR)/libjointsom.so | $(OUT)
	$(CC) $(CFLAGS) $(WARN) $< -o $@ $(SHARED)

$(OUT)/test_abi: $(TESTS)/test_abi.c $(HEADER) $(LIBDIR)/libjointsom.so | $(OUT)
	$(CC) $(CFLAGS) $(WARN) -pthread $< -o $@ $(SHARED)

$(OUT)/answer_queries: $(TESTS)/answer_queries.c $(HEADER) $(LIBDIR)/libjointsom.so | $(OUT)
	$(CC) $(CFLAGS) $(WARN) $< -o $@ $(SHARED)

# The header as C++, unchanged (extern "C", no C-only constructs).
cxx-header:
	$(CXX) -x c++ -std=c++11 -fsyntax-only -Wall -Wextra -Werror -pedantic $(HEADER)

test: $(OUT)/test_abi
	$(OUT)/test_abi $(ROOT)/crates/jointsom-core/tests/data
