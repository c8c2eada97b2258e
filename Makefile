# The README's two commands: `make demo` and `make test`. Each builds .venv
# with the pinned dependencies when it is missing or out of date.
PY := .venv/bin/python
STAMP := .venv/.installed
# Bytecode is cached (in the ignored __pycache__/): the suite starts many Python processes
# and collects the tests three times, and with PYTHONDONTWRITEBYTECODE set each would compile the
# project's modules and pytest rewrite the test modules again.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: demo test lint bench clean

# The envelope's C source too: pip install -e builds bus/_envelope*.so in place from it.
$(STAMP): pyproject.toml setup.py constraints.txt bus/_envelope.c
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	# torch is pinned to the CPU build that lies on this machine's disk;
	# an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	.venv/bin/dnmpc up scenarios/triangle.toml --clock lockstep --seed 1

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n auto --dist loadgroup -m "not alone"
	$(PY) -m pytest -q -m alone

bench: $(STAMP)
	.venv/bin/dnmpc bench codecs --json > benchmarks/results/codecs.json
	.venv/bin/dnmpc bench bus --json > benchmarks/results/bus.json
	.venv/bin/dnmpc bench solver --json > benchmarks/results/solver.json
	.venv/bin/dnmpc bench agent --json > benchmarks/results/agent.json
	.venv/bin/dnmpc bench fleet --agents 3,5,10,20,50 --duration 20 --json > benchmarks/results/fleet.json
	.venv/bin/dnmpc bench transitions --agents 4,8,16 --trials 20 --jobs 2 --json > benchmarks/results/transitions.json
	.venv/bin/dnmpc bench view --json > benchmarks/results/view.json
	.venv/bin/dnmpc design scenarios/oscillator.toml --json > benchmarks/results/design_oscillator.json
	.venv/bin/dnmpc up scenarios/triangle.toml --clock lockstep --seed 1 --out runs/bench-triangle-lockstep
	cp runs/bench-triangle-lockstep/summary.json benchmarks/results/run_triangle_lockstep.json
	.venv/bin/dnmpc up scenarios/v5.toml --clock lockstep --seed 2 --out runs/bench-v5-lockstep
	cp runs/bench-v5-lockstep/summary.json benchmarks/results/run_v5_lockstep.json
	.venv/bin/dnmpc up scenarios/triangle.toml --clock wall --seed 1 --out runs/bench-triangle-wall
	cp runs/bench-triangle-wall/summary.json benchmarks/results/run_triangle_wall.json
	if [ "$$(id -u)" = 0 ]; then .venv/bin/dnmpc bench cluster --json > benchmarks/results/cluster.json; \
	else echo "bench cluster skipped: needs root (network namespaces)"; fi

clean:
	rm -rf .venv build *.egg-info bus/_envelope*.so
