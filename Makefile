.PHONY: install test lint format bench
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
