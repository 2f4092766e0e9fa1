"""`pneuctl config check`: the installed configuration's own check (issue 13), with pneud's strict loader."""

from pathlib import Path

from pneu.cli.main import main

REPO_CONFIG = Path(__file__).resolve().parents[2] / "config" / "rig.yaml"


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_a_valid_file_is_named_with_why_it_was_chosen(tmp_path, capsys, monkeypatch):
    rc, out, err = _run(["config", "check", "--config", str(REPO_CONFIG)], capsys)
    assert rc == 0 and err == ""
    assert out.startswith(f"{REPO_CONFIG}: valid rig configuration (given by --config): ")
    # every section and every key of the file is checked: counted here from the YAML itself
    import yaml
    doc = yaml.safe_load(REPO_CONFIG.read_text())
    assert f"{len(doc)} sections, {sum(len(v) for v in doc.values())} keys checked" in out
    assert len(doc) == 15
    copy = tmp_path / "rig.yaml"
    copy.write_text(REPO_CONFIG.read_text())
    monkeypatch.setenv("PNEU_CONFIG", str(copy))
    rc, out, _ = _run(["config", "check"], capsys)
    assert rc == 0 and out.startswith(f"{copy}: valid rig configuration (from $PNEU_CONFIG)")


def test_a_mistake_is_one_line_naming_file_and_key(tmp_path, capsys):
    bad = tmp_path / "rig.yaml"
    bad.write_text(REPO_CONFIG.read_text().replace("  z_mm: -300.0", "  z_mmm: -300.0", 1))
    rc, out, err = _run(["config", "check", "--config", str(bad)], capsys)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pneuctl: error: {bad}: bed.z_mmm: unknown key")
    for data, want in ((b"\x89PNG\r\n\x1a\n\0\0", "not a text YAML file (byte 0 is not UTF-8)"),
                       (b"bed: [1, 2\n", "not valid YAML")):
        bad.write_bytes(data)
        rc, out, err = _run(["config", "check", "--config", str(bad)], capsys)
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and want in lines[0] and str(bad) in lines[0], err
    rc, _, err = _run(["config", "check", "--config", str(tmp_path / "none.yaml")], capsys)
    assert rc == 2 and "configuration file not found" in err
