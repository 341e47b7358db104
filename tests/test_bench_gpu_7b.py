"""``benchmarks/gpu_7b.py``: the CPU smoke run on the tiny backbone (the GPU run's code path, tiny sizes),
and the 7B-only pieces (configuration, processor, random base) on the meta device."""

import importlib.util
import json
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_7b.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("gpu_7b", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_smoke_run_writes_json_and_table(bench, tmp_path):
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert bench.main(["--smoke", "--out", str(tmp_path)]) == 0
    finally:
        torch.set_num_threads(n)
    res = json.loads((tmp_path / "gpu_7b.json").read_text())
    assert res["backbone"] == "tiny" and res["counts"]["match"]
    for b in ("batch_1", "batch_3"):
        assert 0 < res["bf16"]["plan"][b]["p50_ms"] <= res["bf16"]["plan"][b]["p95_ms"]
    assert res["bf16"]["ground"]["new_tokens"] > 0 and res["bf16"]["switch"]["p50_ms"] > 0
    for on in (False, True):
        train = res["bf16"]["train"][f"checkpointing_{on}"]
        assert train["samples_per_s"] > 0 and train["loss_finite"]
    if importlib.util.find_spec("bitsandbytes") is None:
        assert "bitsandbytes" in res["4bit"]["skipped"]
    else:
        assert res["4bit"]["linear4bit_layers"] == 14 and res["4bit"]["train"]["checkpointing_True"]["loss_finite"]
    md = (tmp_path / "gpu_7b.md").read_text()
    assert "| planning step, batch 3, p50 ms |" in md and "gradient checkpointing on" in md


def test_7b_config_processor_and_random_base_on_meta(bench):
    from dearllava.models.vlm.params import planner_parameter_counts

    config, processor = bench.model_config_and_processor(bench.VICUNA_7B)
    assert config.image_token_index == processor.tokenizer.convert_tokens_to_ids("<image>") < 32064
    model = bench.random_base(config, torch.device("meta"), torch.bfloat16)
    assert next(model.parameters()).dtype == torch.bfloat16
    assert sum(p.numel() for p in model.parameters()) == planner_parameter_counts(bench.VICUNA_7B).backbone
