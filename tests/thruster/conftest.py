"""Shared synthetic bench recordings for the thruster tests (generated once per session)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tjff_ocp.thruster.bench import write_bench_csv
from tjff_ocp.thruster.synth import preset, synth_bench


@pytest.fixture(scope="session")
def bench_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One realistic synthetic recording per medium (hysteresis, noise, vibration), as CSV."""
    d = tmp_path_factory.mktemp("bench")
    out = {}
    for medium in ("water", "air"):
        path = d / f"bench_{medium}.csv"
        write_bench_csv(path, synth_bench(preset(medium, seed=1)), comment=f"synthetic {medium} bench")
        out[medium] = path
    return out
