# cntqc build and run targets. Everything a fresh machine needs installs from here.
#
#   make calibrate   stage one (ASE + LAMMPS) and stage two (fit) for every bridge type
#   make validate    the paper's Fig. 4: LAMMPS against the shell solver (validation/fig4/)
#   make run         run a scene with the shell solver (SCENE=scenes/dwcnt_compression.json)
#   make sweep       a bridge type x density x load sweep (SWEEP=sweeps/reduced.json): runs, report
#   make test        the whole test suite (Rust + Python)
#   make setup       Python virtual environment (pinned ASE, LAMMPS) and the Rust build
#
# Builds and the virtual environment live in a cache outside the work tree so that
# sessions and CI on the same machine reuse them.

CNTQC_CACHE ?= $(HOME)/.cache/cntqc
export CARGO_TARGET_DIR ?= $(CNTQC_CACHE)/target
VENV ?= $(CNTQC_CACHE)/venv
PY := $(VENV)/bin/python
LMP := $(VENV)/bin/lmp
REQS := calibration/requirements.txt
VENV_STAMP := $(VENV)/.cntqc-$(shell sha256sum $(REQS) | cut -c1-16)
CNTQC := $(CARGO_TARGET_DIR)/release/cntqc
JOBS ?= $(shell nproc)
export CNTQC_LMP := $(LMP)
# The Rust core reads CH.rebo from the installed LAMMPS in $(CNTQC_CACHE)/venv.
export CNTQC_CACHE
export CNTQC_VENV := $(VENV)
export PYTHONPATH := $(CURDIR)/calibration

SCENE ?= scenes/dwcnt_compression.json
SWEEP ?= sweeps/reduced.json
SWEEP_DIR = $(basename $(SWEEP))
SWEEP_JOBS ?= $(JOBS)

.PHONY: setup venv build calibrate fit table run sweep sweep-plan test test-rust test-physics test-python \
        fixtures bench bench-post bench-post-piece bench-post-audit bench-escape bench-rust validate stress fmt lint clean

setup: venv build

venv: $(VENV_STAMP)

# The stamp name carries the requirements hash, so a changed pin makes a new stamp; file
# times are not used (a fresh clone must not rebuild a matching environment).
$(VENV_STAMP):
	@echo "==> creating Python environment in $(VENV)"
	@command -v python3 >/dev/null || { echo "error: python3 not found; install Python >= 3.10" >&2; exit 1; }
	rm -rf $(VENV)
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r $(REQS)
	@$(LMP) -h | grep -qw rebo || { echo "error: $(LMP) lacks pair_style rebo (MANYBODY package)" >&2; exit 1; }
	@echo "==> LAMMPS: $$($(LMP) -h | grep -m1 -i 'Large-scale')"
	touch $@

build:
	cargo build --release --locked

calibrate: setup
	$(PY) -m cntqc_calib run --jobs $(JOBS)
	$(CNTQC) fit
	$(CNTQC) table --format md

fit: build
	$(CNTQC) fit

table: build
	$(CNTQC) table --format md

# Run a scene with the shell solver: runs/<scene file name>/ (replaced if present).
run: setup
	$(CNTQC) run $(SCENE) --out runs/$(basename $(notdir $(SCENE))) --force

# A sweep (README, src/sweep): the case scenes, then every case not yet done (by content key),
# SWEEP_JOBS at a time with one solver thread each, then $(SWEEP_DIR)/report/ (also after a
# failed case). The same plan runs on a Slurm cluster: sbatch $(SWEEP_DIR)/sweep.sbatch.
sweep: sweep-plan
	$(MAKE) -f $(SWEEP_DIR)/Makefile -k -j $(SWEEP_JOBS) CNTQC=$(CNTQC) all; s=$$?; \
	  $(CNTQC) sweep report $(SWEEP_DIR) && exit $$s

sweep-plan: setup
	$(CNTQC) sweep plan $(SWEEP) --out $(SWEEP_DIR)

test: test-rust test-python

test-rust: venv
	cargo test --release --locked

# The physics alone, without the polars/plotters output layer: fast edit-test loop.
test-physics: venv
	cargo test --release --locked --no-default-features

test-python: venv
	$(PY) -m pytest -q calibration/tests

# Regenerate the committed LAMMPS reference fixtures of the constitutive core.
fixtures: venv
	$(PY) -m cntqc_calib.fixtures --out tests/fixtures/lammps

# Run time against error, QC against LAMMPS (bench/README.md): bench/results.csv,
# bench/summary.json, bench/pareto.png. BENCH_ARGS=--quick: smoke test (about a minute);
# BENCH_ARGS="--only NAME": one setting; BENCH_ARGS=--force-lammps: fresh LAMMPS timings.
bench: setup bench-rust
	$(PY) bench/run_bench.py --threads $(JOBS) $(BENCH_ARGS)

# The paper's Fig. 4, atomistic (LAMMPS, cntqc_calib.fig4_lammps) against multiscale (cntqc run
# of scenes/fig4_*.json), non-bridged and 1 % sp3, 3 seeds each: validation/fig4/curves.csv,
# ensemble.csv, metrics.json, fig4.png. Refits stale bridge parameters first. Non-zero exit when
# a gated case misses its limits. VALIDATE_ARGS="--cases nonbridged": one case;
# VALIDATE_ARGS="--seeds 1": one seed.
validate: setup
	$(PY) validation/run_validate.py $(VALIDATE_ARGS)

# The post-buckling resolution study of the Fig. 4 DWCNT (bench/post_buckling.py, cases in
# bench/post_buckling.json): bench/post_buckling.csv, post_buckling_limit.json, post_buckling.png.
bench-post: setup
	$(PY) bench/post_buckling.py --jobs $(JOBS) --binary $(CNTQC)

# The same on the 6 nm piece of the 10-wall tube to 4 %, each setting against the reference
# model at every converged load (issue 8): bench/post_buckling_mwcnt10{.csv,.png,_steps.csv}.
# About 40 minutes on 2 cores (the reference, exact vdW on 2.5 A, takes most of it).
bench-post-piece: setup
	$(PY) bench/post_buckling.py --config bench/post_buckling_mwcnt10.json --jobs $(JOBS) --binary $(CNTQC)

# Model error against branch on the same piece: four of its cases with a relaxed vdW audit (the
# exact model minimised from every state of the local runs, the local one from the reference's):
# bench/post_buckling_mwcnt10_audit{.csv,.png,_steps.csv}, about 40 minutes.
bench-post-audit: setup
	$(PY) bench/post_buckling.py --config bench/post_buckling_mwcnt10_audit.json --jobs $(JOBS) --binary $(CNTQC)

# The escape (solver.escape) on the Fig. 4 DWCNT: searches at rebuilds and the stability check
# against none (README, unstable modes): bench/escape_dwcnt{.csv,.png}, about 3 minutes.
bench-escape: setup
	$(PY) bench/post_buckling.py --config bench/escape_dwcnt.json --jobs $(JOBS) --binary $(CNTQC)

# The stress suite: 1,250 seeded cases (1,000 solves) (perturbed starts, extreme compression, twist and
# tension, bridges breaking, near-degenerate meshes, malformed scenes), each ending converged
# or with a typed reason: stress/summary.md (the README's table), summary.json, cases.csv.
# STRESS_ARGS="--only 17": replay one case; a CI-sized subset runs in `make test`.
stress: build
	$(CNTQC) stress --out stress $(STRESS_ARGS)

# The divan micro-benchmarks of the Rust core (evaluation cost, vdW models, preconditioner,
# what skipping unneeded work saves) and of one VTU output (with the `tables` feature).
bench-rust: venv
	cargo bench --locked --no-default-features
	cargo bench --locked --bench output

fmt:
	cargo fmt

lint:
	cargo fmt --check
	cargo clippy --release --locked --all-targets -- -D warnings

clean:
	rm -rf calibration/runs
