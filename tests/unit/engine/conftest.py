"""Engine fixtures: a local store, in-process jobs and the counting fake pipeline."""

from __future__ import annotations

import pytest
from fake_pipeline import FakePipeline  # pytest puts this folder on sys.path (rootdir-less tests)

from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import Engine
from sqgrasp.jobs import InProcessJobQueue
from sqgrasp.model_builder.service import ModelBuilderFn
from sqgrasp.settings import Settings
from sqgrasp.store.local import LocalStore


@pytest.fixture
def settings(tmp_path) -> Settings:
    return Settings(store=str(tmp_path / "store"), nearest_cache_size=2)


@pytest.fixture
def make_engine(settings):
    """make_engine() -> (Engine, FakePipeline): a new "process" on the same store (or on
    ``with_settings``' store), with the model builder ``model_builder`` (None: the real one);
    closed after the test."""
    made: list[Engine] = []

    def make(
        model_builder: ModelBuilderFn | None = None, with_settings: Settings | None = None
    ) -> tuple[Engine, FakePipeline]:
        s = settings if with_settings is None else with_settings
        fake = FakePipeline()
        e = Engine(
            LocalStore(s.store), InProcessJobQueue(), s, pipeline=fake, model_builder=model_builder
        )
        made.append(e)
        return e, fake

    yield make
    for e in made:
        e.close()


@pytest.fixture
def chair_obj() -> bytes:
    m = box_chair()
    lines = ["v " + " ".join(repr(float(c)) for c in row) for row in m.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in m.faces]
    return ("\n".join(lines) + "\n").encode()  # an OBJ ends with a newline (mesh_records)
