# The two entry points of README.md: `make demo` renders the default scene, `make test` runs
# the test suite. Both install what a fresh Debian 12 machine lacks first.
SHELL := /bin/bash
export PATH := $(HOME)/.cargo/bin:$(PATH)
CARGO ?= cargo
SCENE ?= scenes/smoky-box.toml
OUT ?= out

.PHONY: deps deps-test build demo demo-smoke test lint bench clean install check-header

deps:
	@bash scripts/install-deps.sh

# What the tests need besides: Slurm and munge for tests/slurm.sh (`make demo` does without).
deps-test:
	@bash scripts/install-deps.sh --test

build: deps
	$(CARGO) build --release --locked

demo: build
	@mkdir -p $(OUT)
	./target/release/beamrad render $(SCENE) -o $(OUT)/smoky-box.exr -o $(OUT)/smoky-box.png --stats $(OUT)/smoky-box.json
	@echo "demo: $(OUT)/smoky-box.exr, $(OUT)/smoky-box.png and $(OUT)/smoky-box.json"

# The heterogeneous demo: the smoke plume of scenes/plume.vdb (an OpenVDB grid; regenerate it
# with `cargo run --release --example make_plume`), lit by a spot and an area light.
demo-smoke: build
	@mkdir -p $(OUT)
	./target/release/beamrad render scenes/plume.toml -o $(OUT)/plume.exr -o $(OUT)/plume.png --stats $(OUT)/plume.json
	@echo "demo-smoke: $(OUT)/plume.exr, $(OUT)/plume.png and $(OUT)/plume.json"

# Then the tests whose values pass through Embree's hits again, under the SSE4.2 kernels and
# (where the CPU has them) AVX2 instead of the default AVX: the suite holds on any CPU, and the
# bit-identity across kernels is checked where it is promised (docs/determinism.md).
ISA_TESTS := --test cli --test photon_maps -- bench_json kernel thread_count bbh_and_embree
# Last, `beamrad farm slurm` on a Slurm started on this machine (tests/slurm.sh), with the
# beamrad binary the tests above ran (cargo names it; no second build).
test: deps-test
	$(CARGO) test --locked
	BEAMRAD_EMBREE_CONFIG=isa=sse4.2 $(CARGO) test --locked $(ISA_TESTS)
	if grep -qw avx2 /proc/cpuinfo; then \
	  BEAMRAD_EMBREE_CONFIG=isa=avx2 $(CARGO) test --locked $(ISA_TESTS); fi
	BEAMRAD=$$($(CARGO) test --locked --no-run --message-format=json 2>/dev/null \
	  | grep -o '"executable":"[^"]*/beamrad"' | head -n 1 | cut -d'"' -f4) \
	  bash tests/slurm.sh

lint: deps
	$(CARGO) fmt --check
	$(CARGO) clippy --locked --all-targets -- -D warnings

bench: deps
	$(CARGO) bench --locked

# `make install PREFIX=/opt/beamrad`: the C API (header, libbeamrad.so, libbeamrad.a) and
# pkg-config files beamrad.pc (shared; --static adds what the archive needs) and
# beamrad-static.pc (the archive by path). DESTDIR is honoured for packaging; CARGO_PROFILE=dev
# installs the (faster to build) dev-profile libraries.
PREFIX ?= /usr/local
CARGO_PROFILE ?= release
PROFILE_DIR := $(if $(filter dev,$(CARGO_PROFILE)),debug,$(CARGO_PROFILE))
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n 1)

install: deps
	$(CARGO) build --locked --lib --profile $(CARGO_PROFILE)
	install -d $(DESTDIR)$(PREFIX)/include $(DESTDIR)$(PREFIX)/lib/pkgconfig
	install -m 644 ffi/include/beamrad.h $(DESTDIR)$(PREFIX)/include/
	install -m 755 target/$(PROFILE_DIR)/libbeamrad.so $(DESTDIR)$(PREFIX)/lib/
	install -m 644 target/$(PROFILE_DIR)/libbeamrad.a $(DESTDIR)$(PREFIX)/lib/
	for pc in beamrad beamrad-static; do \
	  sed -e 's|@PREFIX@|$(PREFIX)|g' -e 's|@VERSION@|$(VERSION)|g' ffi/$$pc.pc.in \
	    > $(DESTDIR)$(PREFIX)/lib/pkgconfig/$$pc.pc; \
	done
	@echo "installed into $(DESTDIR)$(PREFIX); build with: c++ app.cpp \$$(pkg-config --cflags --libs beamrad)"

# The header's acceptance checks alone (tests/capi.rs runs them too): it compiles as C99 and
# C++17 with -Wall -Werror -pedantic, and every function it declares is exported.
check-header:
	$(CARGO) build --locked --lib
	printf '#include "beamrad.h"\nint main(void) { return 0; }\n' > target/check-header.c
	cc -std=c99 -Wall -Wextra -Werror -pedantic -Iffi/include -fsyntax-only target/check-header.c
	c++ -x c++ -std=c++17 -Wall -Wextra -Werror -pedantic -Iffi/include -fsyntax-only target/check-header.c
	@missing=$$(comm -23 \
	  <(grep -o '\bbeamrad_[a-z0-9_]*(' ffi/include/beamrad.h | tr -d '(' | sort -u) \
	  <(nm -D --defined-only target/debug/libbeamrad.so | awk '{print $$3}' | sort -u)); \
	if [ -n "$$missing" ]; then echo "declared but not exported: $$missing"; exit 1; fi
	@echo "check-header: ok"

clean:
	$(CARGO) clean
	rm -rf $(OUT)
