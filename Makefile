# Thin wrapper over CMake. `make test` and `make demo` work from a fresh clone on their own:
# each installs the dependencies (deploy/install-deps.sh, idempotent) and builds first.

BUILD_DIR ?= build
BUILD_TYPE ?= RelWithDebInfo
JOBS ?= $(shell nproc)
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
BUF := .tools/node_modules/.bin/buf
FORMAT_FILES = $(shell git ls-files '*.h' '*.hpp' '*.cpp' '*.cc' '*.proto' | grep -v '^proto/google/')

.PHONY: all deps configure build test demo bench lint format clean

all: build

deps:
	$(SUDO) bash deploy/install-deps.sh

configure: deps
	@if [ ! -f $(BUILD_DIR)/CMakeCache.txt ]; then \
	  cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=$(BUILD_TYPE); \
	fi

build: configure
	cmake --build $(BUILD_DIR) -j $(JOBS)

test: build
	ctest --test-dir $(BUILD_DIR) --output-on-failure -j $(JOBS) --timeout 600

demo: build
	bash clients/demo/demo.sh $(BUILD_DIR)

bench: build
	bash tests/run-benchmarks.sh $(BUILD_DIR)

lint: deps
	$(BUF) lint proto
	clang-format --dry-run --Werror $(FORMAT_FILES)

format:
	clang-format -i $(FORMAT_FILES)

clean:
	rm -rf $(BUILD_DIR)
