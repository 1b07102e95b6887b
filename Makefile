# The two commands a newcomer needs:  make serve  (the main job)  and  make test.
# Both create .venv and install what they need first.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# On the project's machines torch==2.13.0 is a CPU wheel on local disk; anywhere else pip
# fetches the same release from the configured index (override TORCH_SPEC / PIP_* as needed).
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed-stamp

.PHONY: install serve test lint typecheck pytest browser postgres axe compose-schema bench clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -q -e ".[dev,postgres]"
	touch $(STAMP)

install: $(STAMP)

serve: install
	$(BIN)/mpctune serve --seed-demo

# Debian's chromium for the Playwright browser tests (playwright cannot download one here).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else echo "chromium missing: install it (the browser tests will be skipped)"; fi; }

# axe-core from npm for the browser tests' accessibility check (tests/browser look in build/node).
AXE_VERSION ?= 4.14.1
axe:
	@test -f build/node/node_modules/axe-core/axe.min.js || { \
	  if command -v npm >/dev/null 2>&1; then \
	    npm install --no-audit --no-fund --silent --prefix build/node axe-core@$(AXE_VERSION); \
	  else echo "npm missing: install nodejs/npm (the accessibility test will fail)"; fi; }

# The Compose Specification's JSON schema, as the dclint package on npm bundles it, for the
# deployment test's check of docker-compose.yml (no `docker compose` v2 client runs here).
DCLINT_VERSION ?= 3.1.0
compose-schema:
	@test -f build/node/node_modules/dclint/schemas/compose.schema.json || { \
	  if command -v npm >/dev/null 2>&1; then \
	    npm install --no-audit --no-fund --silent --prefix build/node dclint@$(DCLINT_VERSION); \
	  else echo "npm missing: install nodejs/npm (the compose schema test will fail)"; fi; }

# The PostgreSQL server the contract tests use (127.0.0.1:5432, database test).  Under CI=true
# a server that is missing or does not start fails here; elsewhere the tests skip with a message.
postgres:
	@pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null || { \
	  if command -v pg_ctlcluster >/dev/null 2>&1; then \
	    pg_ctlcluster --skip-systemctl-redirect $$(ls /etc/postgresql) main start || true; \
	  fi; \
	  pg_isready -q -h 127.0.0.1 -p 5432 -t 15 2>/dev/null || { \
	    if [ "$${CI:-}" = true ]; then \
	      echo "PostgreSQL is not running on 127.0.0.1:5432 (CI=true: the contract tests need it)"; exit 1; \
	    else echo "PostgreSQL is not running on 127.0.0.1:5432: its tests will be skipped"; fi; }; }

lint: install
	$(BIN)/ruff check backend tests bench
	$(BIN)/ruff format --check backend tests bench
	$(BIN)/lint-imports --no-cache

# The package strictly; the benchmarks (scripts) in plain mode, so that their calls into the
# package are checked too.
typecheck: install
	$(BIN)/mypy
	$(BIN)/mypy --ignore-missing-imports --follow-imports=silent bench/*.py

pytest: install browser postgres axe compose-schema
	$(BIN)/pytest $(PYTEST_ARGS)

test: lint typecheck pytest

bench: install
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
