.PHONY: install test lint format bench lock lock-install
# torch==2.13.0 first: the CPU build where a local wheel provides it (as on CI); see
# README "Install and run" for PyTorch's CPU index elsewhere
install:
	python -m pip install torch==2.13.0 && python -m pip install -e ".[dev]"
test:
	MUJOCO_GL=egl python -m pytest
lint:
	ruff check pcbf_gym agents scripts tests
format:
	ruff format pcbf_gym agents scripts tests
bench:
	python scripts/bench_filter.py && python scripts/bench_env.py
# the exact versions of requirements/lock.txt (the committed results' environment)
lock-install:
	python -m pip install torch==2.13.0 -r requirements/lock.txt && python -m pip install --no-deps -e .
# rewrite the lock from this environment (after a fresh install passed the tests)
lock:
	{ sed -n 1,3p requirements/lock.txt; python -m pip freeze --exclude-editable | \
	  sed 's/^torch==\(.*\)+cpu$$/torch==\1/' | grep -v '^pcbf'; } > requirements/lock.new && \
	mv requirements/lock.new requirements/lock.txt
