# The two entry points of README.md: `make demo` renders the default scene, `make test` runs
# the test suite. Both install what a fresh Debian 12 machine lacks first.
SHELL := /bin/bash
export PATH := $(HOME)/.cargo/bin:$(PATH)
CARGO ?= cargo
SCENE ?= scenes/smoky-box.toml
OUT ?= out

.PHONY: deps build demo test lint bench clean

deps:
	@bash scripts/install-deps.sh

build: deps
	$(CARGO) build --release --locked

demo: build
	@mkdir -p $(OUT)
	./target/release/beamrad render $(SCENE) -o $(OUT)/smoky-box.exr -o $(OUT)/smoky-box.png --stats $(OUT)/smoky-box.json
	@echo "demo: $(OUT)/smoky-box.exr, $(OUT)/smoky-box.png and $(OUT)/smoky-box.json"

test: deps
	$(CARGO) test --locked

lint: deps
	$(CARGO) fmt --check
	$(CARGO) clippy --locked --all-targets -- -D warnings

bench: deps
	$(CARGO) bench --locked

clean:
	$(CARGO) clean
	rm -rf $(OUT)
