# The README's two commands: `make demo` and `make test`. Each builds .venv
# with the pinned dependencies when it is missing or out of date.
PY := .venv/bin/python
STAMP := .venv/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml constraints.txt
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
	$(PY) -m pytest -q

bench: $(STAMP)
	.venv/bin/dnmpc bench codecs --json > benchmarks/results/codecs.json
	.venv/bin/dnmpc bench bus --json > benchmarks/results/bus.json
	.venv/bin/dnmpc bench solver --json > benchmarks/results/solver.json
	.venv/bin/dnmpc bench agent --json > benchmarks/results/agent.json
	.venv/bin/dnmpc design scenarios/oscillator.toml --json > benchmarks/results/design_oscillator.json

clean:
	rm -rf .venv build *.egg-info
