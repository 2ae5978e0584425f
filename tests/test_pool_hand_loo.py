"""tools/pool_hand_loo.py: folds are pooled by crops, not averaged."""

import json

from tools import pool_hand_loo


def fold(acc: float, crops: int, shipped: float) -> dict:
    one = {"model": {"crops": crops, "accuracy": acc}, "compare": {"crops": crops, "accuracy": shipped}}
    return {"sets": {name: one for name in pool_hand_loo.SETS}}


def test_pooled_weights_by_crops(tmp_path, capsys):
    a, b = fold(0.9, 300, 0.5), fold(0.6, 100, 0.7)
    assert abs(pool_hand_loo.pooled([a, b], "model")["held_out_profile"] - 82.5) < 1e-9
    assert abs(pool_hand_loo.pooled([a, b], "compare")["test_subjects"] - 55.0) < 1e-9
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    png = tmp_path / "bars.png"
    assert pool_hand_loo.main(["--recipe", "X", str(pa), str(pb), "--png", str(png)]) == 0
    assert "| held_out_renderer | 82.50 % | 55.00 % |" in capsys.readouterr().out
    assert png.stat().st_size > 0
