# The Cairn Python package. PYTHON defaults to the repository's .venv.
PYTHON ?= $(if $(wildcard ../.venv/bin/python),../.venv/bin/python,python3)

.PHONY: stubs install test clean

# Generate cairn/v1/ (the gRPC stubs) from ../proto.
stubs:
	$(PYTHON) build_stubs.py

# Install the package (the build generates the stubs itself).
install:
	$(PYTHON) -m pip install .

# The Python tests against the real server (build it first:
# cargo build --workspace --bins).
test:
	./run_tests.sh

clean:
	rm -rf cairn/v1 build dist *.egg-info
