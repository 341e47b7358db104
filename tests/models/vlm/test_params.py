"""Parameter counts of the paper's llava-v1.6-vicuna-7b planner, on the meta device (no weights)."""

from __future__ import annotations

import json

from dearllava.cli.main import main
from dearllava.models.vlm.params import planner_parameter_counts


def test_7b_counts_match_the_paper():
    c = planner_parameter_counts("llava-v1.6-vicuna-7b")
    assert c.lora == 12_582_912  # 32 layers x 3 projections x r 16 x (4096 + 4096)
    assert abs(c.lora - 12.58e6) / 12.58e6 < 0.01
    assert abs(c.head - 4.9e6) / 4.9e6 < 0.05
    assert abs(c.trainable - 17.4e6) / 17.4e6 < 0.01
    assert abs(c.backbone - 7.06e9) / 7.06e9 < 0.005
    assert c.fraction < 0.01


def test_lora_options_change_the_count():
    qkvo = planner_parameter_counts("llava-v1.6-vicuna-7b", lora_targets=("q", "k", "v", "o"))
    assert qkvo.lora == 4 * 12_582_912 // 3


def test_model_info_cli_json(capsys):
    assert main(["model", "info", "--backbone", "llava-v1.6-vicuna-7b", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["parameters"]["lora"] == 12_582_912
    assert info["tokens"]["tiles"] == 5 and info["tokens"]["tile"] == 336
    # 576 (global view, 24 x 24) + 28 unpadded rows x (48 + 1 newline) of the 2 x 2 grid for 360 x 640
    assert info["tokens"]["image_tokens"] == 576 + 28 * 49 == 1948
    assert main(["model", "info", "--backbone", "tiny", "--json"]) == 0
    tiny = json.loads(capsys.readouterr().out)
    assert tiny["tokens"]["image_tokens"] == 234 and tiny["tokens"]["text_tokens"] > 20
