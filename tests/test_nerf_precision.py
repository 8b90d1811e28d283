"""The NeRF MLP's precision: chosen per machine, forced by the setting, recorded, hashed."""

from __future__ import annotations

import json

import pytest
import torch

from activescout.belief.factory import nerf_belief
from activescout.episode.config import EpisodeConfig
from activescout.errors import UserError
from activescout.nerf import get_profile, precision
from activescout.nerf.config import with_precision
from activescout.sweep.grid import identity_hash

NO_BF16 = {"model": "Test CPU without bf16", "flags": ["avx2", "fma", "avx512f"]}
AMX = {"model": "Test CPU with AMX", "flags": ["avx2", "avx512f", "avx512_bf16", "amx_bf16"]}


@pytest.fixture
def cache_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return tmp_path


def _machine(monkeypatch, info, fp32_ms=None, bf16_ms=None):
    """Pretend to run on a CPU with ``info``; count the benchmark's runs."""
    monkeypatch.setattr(precision, "cpu_info", lambda: dict(info))
    calls = []

    def fake_bench(bf16, **_):
        calls.append(bf16)
        return bf16_ms if bf16 else fp32_ms

    monkeypatch.setattr(precision, "mlp_step_ms", fake_bench)
    return calls


def test_a_setting_other_than_auto_is_taken_as_given(monkeypatch, cache_home):
    calls = _machine(monkeypatch, NO_BF16)
    assert precision.choose("bf16") == {"precision": "bf16", "chosen_by": "setting"}
    assert precision.resolve("fp32") == "fp32"
    assert calls == []


def test_auto_without_bf16_instructions_is_fp32_without_a_benchmark(monkeypatch, cache_home):
    calls = _machine(monkeypatch, NO_BF16)
    assert precision.choose("auto") == {"precision": "fp32", "chosen_by": "cpu flags"}
    assert calls == [] and not precision.cache_path().exists()


@pytest.mark.parametrize(("fp32_ms", "bf16_ms", "want"), [(40.0, 12.0, "bf16"),
                                                          (20.0, 30.0, "fp32")])
def test_auto_with_bf16_instructions_benchmarks_once_per_machine(monkeypatch, cache_home,
                                                                 fp32_ms, bf16_ms, want):
    calls = _machine(monkeypatch, AMX, fp32_ms, bf16_ms)
    first = precision.choose("auto")
    assert first["precision"] == want and first["chosen_by"] == "benchmark"
    assert (first["fp32_ms"], first["bf16_ms"]) == (fp32_ms, bf16_ms)
    assert sorted(calls) == [False, True]
    assert precision.choose("auto") == first and len(calls) == 2  # from the cache
    cached = json.loads(precision.cache_path().read_text())
    (key,) = cached
    assert AMX["model"] in key and "amx_bf16" in key and torch.__version__ in key
    # another CPU (or torch) is another entry, measured again
    _machine(monkeypatch, {**AMX, "model": "Another CPU"}, bf16_ms, fp32_ms)
    assert precision.choose("auto")["precision"] != want
    assert len(json.loads(precision.cache_path().read_text())) == 2


def test_cpu_info_reads_the_model_and_the_flags_that_matter():
    info = precision.cpu_info()
    assert info["model"]
    assert set(info["flags"]) <= set(precision.RECORDED_FLAGS)


def test_the_micro_benchmark_times_both_precisions():
    assert 0.0 < precision.mlp_step_ms(False, points=256, repeats=1) < 5000.0
    assert 0.0 < precision.mlp_step_ms(True, points=256, repeats=1) < 5000.0


def test_bad_precision_is_refused():
    with pytest.raises(UserError, match="unknown precision 'fp16'; choose auto, fp32 or bf16"):
        EpisodeConfig(precision="fp16")
    with pytest.raises(UserError, match="choose one of auto, fp32, bf16"):
        precision.check_precision("half")
    with pytest.raises(ValueError, match="fp32 or bf16"):
        with_precision(get_profile("tiny"), "auto")
    assert precision.PRECISIONS == ("auto", "fp32", "bf16")  # the config's own list


def test_precision_is_part_of_a_nerf_runs_identity(monkeypatch, cache_home):
    _machine(monkeypatch, NO_BF16)
    base = EpisodeConfig(policy="nerf-mi")
    hashes = {p: identity_hash(base.override(precision=p).identity())
              for p in ("auto", "fp32", "bf16")}
    assert hashes["fp32"] != hashes["bf16"]
    assert hashes["auto"] == hashes["fp32"]  # auto is what it resolves to on this machine
    identity = base.override(precision="bf16").identity()
    assert identity["config"]["precision"] == "bf16" and identity["nerf"]["trainer"]["bf16"]
    assert not base.identity()["nerf"]["trainer"]["bf16"]


def test_the_belief_trains_in_the_resolved_precision(small_city, monkeypatch, cache_home):
    _machine(monkeypatch, NO_BF16)
    for setting, bf16 in (("auto", False), ("bf16", True), ("fp32", False)):
        config = EpisodeConfig(policy="nerf-mi", nerf_profile="tiny", device="cpu",
                               precision=setting)
        belief = nerf_belief(config, small_city)
        assert all(f.bf16 is bf16 for f in belief.nerf.fields)
        assert belief.nerf.cfg.trainer.bf16 is bf16


def test_cli_refuses_an_unknown_precision(tmp_path):
    from typer.testing import CliRunner

    from activescout.cli.main import app

    result = CliRunner().invoke(app, ["run", "--precision", "half", "--run-dir",
                                      str(tmp_path / "run")])
    assert isinstance(result.exception, UserError) and "unknown precision" in str(
        result.exception)
    assert not (tmp_path / "run").exists()
    result = CliRunner().invoke(app, ["nerf-fit", "--precision", "half", "--images", "1"])
    assert isinstance(result.exception, UserError) and "unknown precision" in str(
        result.exception)
