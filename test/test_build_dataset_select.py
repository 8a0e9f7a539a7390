"""Bag selection of ``tgn build-dataset`` (several folders, --include patterns)."""
import pytest

from tgn_ros.jobs.build_dataset import bag_stride, main, parse_stride_for, select_bags


def test_select_bags_from_folders_and_patterns(tmp_path, capsys):
    for rel in ("a/train/x__medium__s1.mcap", "a/train/x__high__s1.mcap", "a/val/v__medium__s1.mcap",
                "b/train/y__medium__s2__halts.mcap", "b/train/notes.txt"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"")
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    names = lambda bags: [p.rsplit("/", 1)[1] for p in bags]
    assert names(select_bags([a, b])) == ["x__high__s1.mcap", "x__medium__s1.mcap", "v__medium__s1.mcap",
                                          "y__medium__s2__halts.mcap"]
    assert names(select_bags([a, b], ["*__medium__s1.mcap", "*__halts.mcap"])) == [
        "x__medium__s1.mcap", "v__medium__s1.mcap", "y__medium__s2__halts.mcap"]
    assert select_bags([a, a + "/train"], ["x__high*"]) == [a + "/train/x__high__s1.mcap"]  # no duplicates
    assert main(["--bags", a, "--include", "nothing*", "--out", str(tmp_path / "ds")]) == 2
    assert "matching 'nothing*'" in capsys.readouterr().err


def test_stride_for_patterns_first_match_wins(tmp_path, capsys):
    rules = [parse_stride_for("USA_*.mcap=0.1"), parse_stride_for("fw_*=4")]
    assert rules == [("USA_*.mcap", 0.1), ("fw_*", 4.0)]
    assert bag_stride("/d/train/USA_US101-1_1_T-1.mcap", 2.0, rules) == 0.1
    assert bag_stride("/d/fw_grid_p__high__s1.mcap", 2.0, rules) == 4.0
    assert bag_stride("/d/grid3_a__medium__s1.mcap", 2.0, rules) == 2.0
    assert bag_stride("/d/fw_x.mcap", 2.0, [("fw_*", 3.0), ("*", 1.0)]) == 3.0
    for bad in ("0.1", "=0.1", "x*=0", "x*=-1", "x*=abc", "x*=inf", "x*=nan"):
        with pytest.raises(ValueError):
            parse_stride_for(bad)
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.mcap").write_bytes(b"")
    assert main(["--bags", str(tmp_path / "a"), "--stride-for", "x*", "--out", str(tmp_path / "ds")]) == 2
    assert "GLOB=SECONDS" in capsys.readouterr().err
