"""Bag selection of ``tgn build-dataset`` (several folders, --include patterns)."""
from tgn_ros.jobs.build_dataset import main, select_bags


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
