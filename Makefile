# `make test` and `make demo` set everything up on first use (a fresh clone needs nothing else).
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
ARGS ?=

.PHONY: test demo bench system-deps clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# The CPU build from local disk first, so no dependency can pull a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test,tools,ros2,foxglove,mujoco,piper,ur,xarm]'
	touch $(STAMP)

# Headless Chromium for the dashboard's browser tests (Debian package; nothing is downloaded by a test tool).
system-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else echo "note: chromium not installed and cannot install it (need root + apt-get); browser tests will skip"; fi; }

test: $(STAMP) system-deps
	$(PY) -m pytest $(ARGS)

demo: $(STAMP)
	$(VENV)/bin/teleopd demo $(ARGS)

bench: $(STAMP)
	$(PY) tools/bench_all.py $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
