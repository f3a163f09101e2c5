SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help
PY := .venv/bin/python
MESH ?= tests/data/mp-chair2.obj

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F ':.*## ' '{printf "  %-18s %s\n", $$1, $$2}'

setup: ## create .venv with the pinned packages and build the gRPC stubs
	scripts/bootstrap.sh

viewer-assets: ## install the viewer's three.js (npm ci, package-lock.json) into the package
	scripts/viewer_assets.sh

proto: ## (re)generate the gRPC stubs from proto/
	$(PY) -m sqgrasp.protogen

run: setup ## the main job on the embedded store: decompose, plan and query a chair, then serve
	scripts/run_demo.sh $(MESH)

test: ## set up everything (venv, pins, redis-server), check lint, format and types, run the whole test suite
	scripts/bootstrap.sh --test
	$(MAKE) --no-print-directory lint
	$(PY) -m pytest -q -p no:cacheprovider

test-unit: ## unit tests only
	$(PY) -m pytest -q tests/unit

test-contract: ## contract tests only
	$(PY) -m pytest -q tests/contract

test-integration: ## integration tests only (real redis-server, real processes)
	$(PY) -m pytest -q tests/integration

lint: ## ruff check, ruff format --check, mypy (strict on core, store, jobs, api; pyproject.toml)
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	PYTHONPATH=services $(PY) -m mypy

fmt: ## ruff format
	.venv/bin/ruff format .

bench: ## run the benchmarks (figures printed, nothing asserted)
	.venv/bin/sqgrasp bench

clean: ## remove generated stubs, caches and local stores
	rm -rf services/superq .pytest_cache .ruff_cache .mypy_cache .sqgrasp

.PHONY: help setup viewer-assets proto run test test-unit test-contract test-integration lint fmt bench clean
