# lerobot_tact: `make demo` and `make test` are all a user needs (see README.md).
#
# Every target first makes sure the virtual environment exists and holds the package:
#   - $(VENV) is created with a Python >= 3.12 found on its own (PYTHON=... to choose one):
#     python3.12, python3.13 or python3 on PATH if it is >= 3.12, else pyenv's 3.12 (`pyenv root`/versions/3.12*);
#   - `pip install -e '.[dev]'` runs only when pyproject.toml is newer than the install stamp, so reruns are fast.

VENV ?= .venv
PYTHON ?=
OUT ?= outputs/demo
PYTEST_ARGS ?=

PY := $(VENV)/bin/python
STAMP := $(VENV)/.lerobot_tact-installed

# Headless rendering (EGL); set MUJOCO_GL=osmesa in the environment to override.
MUJOCO_GL ?= egl
export MUJOCO_GL

.DEFAULT_GOAL := help
.PHONY: help venv test demo lint format bench clean distclean

help:
	@echo "make demo    record demos, train TACT (lerobot-train), evaluate (lerobot-eval), report in $(OUT)/"
	@echo "make test    run the fast test suite (pytest, 'slow' tests excluded)"
	@echo "make venv    create $(VENV) and install the package editable with its dev extra"
	@echo "make lint    ruff check + format check"
	@echo "make bench   physics / skin / render, IK (mink vs fast), env-step cost; largest push survived"
	@echo "make clean   remove the demo outputs and caches (distclean also removes $(VENV))"

# Prints the path of the first Python >= 3.12 it finds; fails if there is none.
define FIND_PYTHON
for c in python3.12 python3.13 python3; do \
  p=$$(command -v $$c 2>/dev/null) || continue; \
  "$$p" -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1 && { echo "$$p"; exit 0; }; \
done; \
root=$$(pyenv root 2>/dev/null || echo "$${PYENV_ROOT:-$$HOME/.pyenv}"); \
for p in "$$root"/versions/3.12*/bin/python3.12; do \
  [ -x "$$p" ] && "$$p" -c 'import venv' >/dev/null 2>&1 && { echo "$$p"; exit 0; }; \
done; \
exit 1
endef

$(PY):
	@py="$(PYTHON)"; \
	if [ -z "$$py" ]; then \
	  py=$$( $(FIND_PYTHON) ) || { \
	    echo "error: no Python >= 3.12 found (tried python3.12, python3.13, python3 on PATH and pyenv)." >&2; \
	    echo "       Install Python 3.12, e.g. 'pyenv install 3.12' or 'apt install python3.12 python3.12-venv'," >&2; \
	    echo "       or pass one: make PYTHON=/path/to/python3.12 ..." >&2; \
	    exit 1; }; \
	fi; \
	echo "creating $(VENV) with $$py ($$("$$py" --version 2>&1))"; \
	"$$py" -m venv "$(VENV)" || { echo "error: '$$py -m venv' failed (on Debian/Ubuntu: apt install python3.12-venv)" >&2; exit 1; }

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install -e '.[dev]'
	@touch "$@"

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q $(PYTEST_ARGS)

demo: $(STAMP)
	$(VENV)/bin/lerobot-tact demo --out $(OUT)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: $(STAMP)
	$(PY) benchmarks/bench_physics.py
	$(PY) benchmarks/bench_ik.py
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_push.py

clean:
	rm -rf $(OUT) .pytest_cache .ruff_cache build dist
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
