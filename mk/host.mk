# Host harness (host/): `make sim` flies the thesis world on the virtual target and prints the
# metrics; `make bench-host` runs the generated-world benchmark; `make bench-sim` times the
# simulator itself (real-time factor, start-up, cost per part of a step; fast vs reference code,
# and with --baseline REV an earlier revision's code).
# All three need only the Python venv (not npm's MicroPython VM nor the AVR toolchain that
# `make setup` adds). Override with
#   make sim SIM_ARGS="--target inprocess --profile ideal"
#   make bench-host BENCH_ARGS="--kind forest --worlds 50"
#   make bench-sim SIM_BENCH_ARGS="--targets inprocess --runs 5 --baseline 86b865c"
.PHONY: sim bench-host bench-sim

SIM_ARGS ?=
BENCH_ARGS ?= --kind mixed --worlds 200 --workers 2

sim: $(STAMP)
	$(PY) -m host sim --world thesis --out out/sim $(SIM_ARGS)

bench-host: $(STAMP)
	$(PY) -m host bench $(BENCH_ARGS)

SIM_BENCH_ARGS ?=

bench-sim: $(STAMP)
	$(PY) -m host.sim_bench $(SIM_BENCH_ARGS)

# MAVLink signing: attack frames accepted (must be 0) and the cost of signing a frame.
#   make bench-signing SIGNING_ARGS="--attacks 200000 --seed 1000001"
.PHONY: bench-signing
SIGNING_ARGS ?=

bench-signing: setup
	$(PY) tools/bench_signing.py $(SIGNING_ARGS)
