# Two entry points, both usable on a fresh machine with only Python 3.11 and pip:
#   make run   - create .venv, install the project, run one episode with embedded defaults
#   make test  - create .venv, install the project with test extras, lint, type-check and run the suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
RUN_ARGS ?=

.PHONY: run test lint venv clean browser promtool

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

venv: $(BIN)/python

run: venv
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/camon run $(RUN_ARGS)

test: venv browser promtool
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# The dashboard test drives Debian's chromium; install it when missing and we
# are root (CI is). Otherwise that one test skips and says why.
browser:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing chromium and chromium-driver for the dashboard test"; \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null \
		|| { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null; } \
		|| echo "could not install chromium: the dashboard browser test will skip"; \
	else echo "chromium missing and not root: the dashboard browser test will skip"; fi

# The metrics test lints a live /metrics with Prometheus' promtool (Debian's
# prometheus package); installed the same way, or that one test skips.
promtool:
	@if command -v promtool >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing prometheus (for promtool) for the metrics test"; \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends prometheus >/dev/null \
		|| { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends prometheus >/dev/null; } \
		|| echo "could not install prometheus: the promtool test will skip"; \
	else echo "promtool missing and not root: the promtool test will skip"; fi

lint: venv
	$(BIN)/ruff check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
