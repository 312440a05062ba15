.PHONY: install test lint format bench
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
