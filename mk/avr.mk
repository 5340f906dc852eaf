# Arduino Mega 2560 port (firmware/arduino) and its simulated board (avrsim)
#   make avr-build   every ELF (HIL, literal, flight, vectors, bench), the host-native vector
#                    runner and the simavr harness, into build/
#   make avr-gen     regenerate the committed C++ headers (and shared_algos/tables_gen.py) from shared_algos
#   make avr-bench   cycle benchmark on the simulated ATmega2560: table + out/avr-bench.json
#   make avr-flight-bench  the FLIGHT firmware at its pins (echo range error, loop period and
#                    jitter, echo -> servo latency, servo widths, SRAM, stack, TELEM): out/avr-flight-bench.json
#   make avr-test    only the AVR tests (also part of `make test`)
#   make hil-bench   table 5.2 over the serial HIL loop (literal and optimised builds): out/hil-bench.json
.PHONY: avr-build avr-gen avr-bench avr-flight-bench avr-test avr-size

AVR_MAKE = $(MAKE) -s -C firmware/arduino PY=$(abspath $(PY))

avr-build: setup
	$(MAKE) -s -C avrsim
	$(AVR_MAKE) all

avr-gen: setup
	$(PY) tools/gen_protocol_cpp.py
	$(PY) tools/gen_params_cpp.py
	$(PY) tools/gen_tables_cpp.py
	$(PY) tools/gen_tables_py.py
	$(PY) tools/gen_mavlink_cpp.py

avr-bench: avr-build
	$(PY) tools/avr_bench.py $(ARGS)

avr-flight-bench: avr-build
	$(PY) -m host.avr_flight_bench --json out/avr-flight-bench.json $(ARGS)

avr-size: avr-build
	$(AVR_MAKE) size

avr-test: avr-build
	$(PY) -m pytest -q tests/test_avr_*.py

# Table 5.2 over the serial HIL loop: the thesis world flown closed-loop in simavr at 115200 baud
# with the literal and the optimised build; table + out/hil-bench.json (ARGS=--max-steps N)
.PHONY: hil-bench
hil-bench: avr-build
	$(PY) -m host.hil_bench $(ARGS)
