# The two set-up commands of the README:
#   make console   install what is needed (once) and start the console on 127.0.0.1:8000
#   make test      install what is needed (once) and run the whole test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
NODE_STAMP := node_modules/.package-lock.json
CHROMIUM := /usr/bin/chromium
PDFTOPPM := /usr/bin/pdftoppm
APT_INSTALL := apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends

.PHONY: console chromium-for-console test bench lint lock clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,dev]'
	touch $(STAMP)

# the patch board's layout engine (elkjs) comes from npm, pinned by package-lock.json and
# served by the app from node_modules; node and npm come from Debian when missing
$(NODE_STAMP): package.json package-lock.json
	@if ! command -v npm >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then $(APT_INSTALL) nodejs npm; \
	  else echo "the patch board needs npm: sudo apt-get install nodejs npm" >&2; exit 1; fi; \
	fi
	npm ci --no-audit --no-fund --loglevel=error
	touch $(NODE_STAMP)

# the browser tests drive Debian's chromium (Playwright cannot download browsers here)
$(CHROMIUM):
	@if [ "$$(id -u)" = 0 ]; then \
	  $(APT_INSTALL) chromium fonts-dejavu-core; \
	else \
	  echo "the browser tests need Debian's chromium: sudo apt-get install chromium" >&2; \
	  exit 1; \
	fi

# the report tests open every PDF page with poppler's pdftoppm
$(PDFTOPPM):
	@if [ "$$(id -u)" = 0 ]; then \
	  $(APT_INSTALL) poppler-utils; \
	else \
	  echo "the report tests need poppler: sudo apt-get install poppler-utils" >&2; \
	  exit 1; \
	fi

# the console's exports and reports need Chromium: installed when we may, else said plainly
chromium-for-console:
	@if [ -x $(CHROMIUM) ]; then :; \
	elif [ "$$(id -u)" = 0 ]; then $(APT_INSTALL) chromium fonts-dejavu-core; \
	else echo "note: saving PNG/SVG and reports is off until Chromium is installed:" \
	  "sudo apt-get install chromium (the console says so too)" >&2; fi

console: $(STAMP) $(NODE_STAMP) chromium-for-console
	$(BIN)/beac serve

test: $(STAMP) $(NODE_STAMP) $(CHROMIUM) $(PDFTOPPM)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python bench/engine.py

lint: $(STAMP)
	$(BIN)/ruff check server tests bench

# requirements.lock, the image's pins: pyproject's dependencies and its build backend,
# for Python 3.11 on every platform, each file's hash.  Existing pins are kept unless
# they no longer satisfy pyproject.toml; `make lock UPGRADE=1` takes the newest.
lock: $(STAMP)
	$(BIN)/python -m pip install -q 'uv>=0.9,<1'
	printf 'setuptools>=77\nwheel\n' | $(BIN)/uv pip compile pyproject.toml - --universal \
	  --python-version 3.11 --generate-hashes --quiet $(if $(UPGRADE),--upgrade) \
	  -o requirements.lock

clean:
	rm -rf $(VENV) .pytest_cache node_modules
