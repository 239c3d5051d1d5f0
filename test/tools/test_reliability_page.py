"""``splatblox-reliability`` (README command): it runs a suite with pytest and writes the page from
what the suite saw, keeping the hand-written part above its marker. Here the suite is one small
real test file, so the page's table must list that file's cases with their real results."""

from __future__ import annotations

from splatblox_ros.tools import reliability


def test_reliability_page_from_a_real_suite_run_keeps_the_hand_written_part(tmp_path, monkeypatch):
    monkeypatch.setattr(reliability, "SUITE", ["test/core/test_checks.py"])
    out = tmp_path / "reliability.md"
    out.write_text("# hand-written rules\n\nkept text\n\n" + reliability.MARKER + "\n\nold generated table\n")
    rc = reliability.main(["--out", str(out)])
    text = out.read_text()
    assert rc == 0
    assert text.startswith("# hand-written rules\n\nkept text\n")
    assert "old generated table" not in text
    rows = [line for line in text.splitlines() if line.startswith("| test/core/test_checks.py |")]
    assert rows and all("| pass |" in line for line in rows), rows
    assert f"{len(rows)} of {len(rows)} passed." in text
    assert "No soak figures given" in text
