"""Schemathesis over the whole REST OpenAPI with every check, at least --cases cases.

    PYTHONPATH=services .venv/bin/python scripts/schemathesis_run.py [--cases 10000] [--seed 0]

Every operation is run in both generation modes (positive: schema-valid requests, which must
be accepted; negative: schema-invalid ones, which must be refused with a 4xx), the same number
of cases each, through the generation of ``tests/contract/schema_fuzz.py`` (real meshes and
images, the rules across fields met). The app runs in process over a temporary local store
and a job queue without a worker (jobs are answered 202 and stay queued). Prints the number
of cases (per operation and mode), the statuses, the 5xx count and the failures per check;
exits 1 if any check failed or any answer was a 5xx. docs/reliability.md has the figures.
"""

# ruff: noqa: T201 - a script that prints its figures
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "contract"))

import schemathesis  # noqa: E402
from schema_fuzz import Tally, all_checks, register_all, run_operation  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402

from sqgrasp import protogen  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=10_000, help="at least this many cases in all")
    ap.add_argument("--seed", type=int, default=0, help="0: hypothesis derandomised (repeatable)")
    args = ap.parse_args(argv)
    protogen.ensure()

    from sqgrasp.api.rest import create_app
    from sqgrasp.engine import Engine
    from sqgrasp.jobs.base import InProcessJobQueue
    from sqgrasp.settings import Settings
    from sqgrasp.store import open_store

    register_all()
    check_names = [check.__name__ for check in all_checks()]
    with tempfile.TemporaryDirectory(prefix="sqgrasp-schemathesis-") as tmp:
        settings = Settings(store=tmp)
        store = open_store(settings.store, settings.max_artifact_bytes, settings.artifact_ttl_s)
        engine = Engine(store, InProcessJobQueue(workers=0), settings)
        schema = schemathesis.openapi.from_asgi("/openapi.json", create_app(engine))
        operations = [
            (path, method.upper())
            for path, methods in schema.raw_schema["paths"].items()
            for method in methods
        ]
        # Operations without inputs have one positive case and no negative one.
        with_inputs = [
            (p, m) for p, m in operations if schema[p][m].path_parameters or schema[p][m].body
        ]
        without = len(operations) - len(with_inputs)
        per_run = math.ceil(max(args.cases - without, 0) / (2 * len(with_inputs)))
        tally = Tally()
        t0 = time.perf_counter()
        for path, method in operations:
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
                if mode is GenerationMode.NEGATIVE and (path, method) not in with_inputs:
                    continue
                run_operation(schema, path, method, mode, per_run, tally, seed=args.seed)
                n = tally.cases[(f"{method} {path}", mode.value)]
                print(f"{n:6d}  {mode.value:8s} {method} {path}", flush=True)
        seconds = time.perf_counter() - t0
        engine.close()

    print(f"\ncases: {tally.total} in {seconds:.0f} s ({per_run} per operation and mode)")
    print("statuses:", ", ".join(f"{s}: {n}" for s, n in sorted(tally.statuses.items())))
    print(f"5xx: {tally.server_errors}")
    print("failures per check:")
    for name in dict.fromkeys([*check_names, *tally.failures]):
        print(f"  {name}: {tally.failures.get(name, 0)}")
    if tally.unsatisfiable:
        print("no cases (unsatisfiable):", ", ".join(tally.unsatisfiable))
    for example in tally.examples.values():
        print("\n" + example)
    return 1 if tally.failures or tally.server_errors else 0


if __name__ == "__main__":
    sys.exit(main())
