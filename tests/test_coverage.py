"""python -m pipeline.coverage: whether a track lies inside the pool a pretrained checkpoint learnt on."""
from __future__ import annotations

import json
import re

import pytest

from pipeline.coverage import main
from rl_env.domains import track_pool
from rl_env.factory import group_config


def test_a_pool_circuit_is_inside_and_a_longer_one_is_named_outside(tmp_path, capsys):
    tracks = {"generated": 2, "seed": 500, "lengths": [40, 80], "builtin": [], "spread": "uniform",
              "width_scale": [1.0, 1.0]}
    checkpoint = tmp_path / "tiny.pt"
    config = {"pretrain": {"tracks": tracks}, "tires": group_config("tires", "turbo")}
    checkpoint.with_suffix(".provenance.json").write_text(json.dumps({"config": config}))
    member = track_pool(2, 500, (40.0, 80.0))[0]
    main(["--checkpoint", str(checkpoint), "--tracks", "--generated", f"{member['seed']}:{member['length']}", "3:450"])
    rows = {line.split(" | ")[0].strip("| "): line for line in capsys.readouterr().out.splitlines()[3:]}
    assert rows[member["name"]].endswith("| inside |")
    assert re.search(r"length 4\d\d m outside the pool's 6\d-\d\d m", rows["gen_s3_450m"])


def test_a_checkpoint_without_provenance_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--checkpoint", str(tmp_path / "on_board.pt"), "--tracks", "c_track"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no provenance found" in err and "only pipeline.pretrain checkpoints have a pool" in err
