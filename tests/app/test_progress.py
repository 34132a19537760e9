"""CLI progress (app.progress) and the overall percent of a run (pipeline.progress)."""

import io

from app.progress import ConsoleProgress
from pipeline.progress import STAGE_WEIGHTS, overall_percent


def test_piped_progress_prints_every_ten_percent_of_every_stage():
    out = io.StringIO()
    p = ConsoleProgress(stream=out)
    for stage in ("facesets", "segment"):
        for i in range(101):
            p(stage, i / 100, f"step {i}")
    p.close()
    lines = out.getvalue().splitlines()
    seg = [ln for ln in lines if ln.startswith("segment:")]
    assert [int(ln.split()[1].rstrip("%")) for ln in seg] == list(range(0, 101, 10))
    assert len(lines) == 22 and "(run 55%" in seg[-1]  # load 2 + facesets 8 + segment 45 of 100
    assert all(" s) " in ln for ln in lines)


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_terminal_progress_draws_a_bar_per_stage():
    out = _Tty()
    p = ConsoleProgress(stream=out)
    for stage in ("facesets", "segment"):
        for i in range(0, 101, 25):
            p(stage, i / 100, "working")
    p.close()
    text = out.getvalue()
    assert "facesets" in text and "segment" in text and "100%" in text


def test_overall_percent_rises_through_the_stages_to_100():
    seq = [overall_percent(s, pct) for s in STAGE_WEIGHTS if s != "print" for pct in (0, 50, 100)]
    assert seq == sorted(seq) and seq[0] == 0.0 and seq[-1] == 100.0
    assert overall_percent("queued", 0.0) == 0.0 and overall_percent("certify", 40.0, "succeeded") == 100.0
    assert overall_percent("print", 50.0) == overall_percent("mold", 50.0)
    assert abs(sum(STAGE_WEIGHTS.values()) - 100.0) < 1e-9


def test_removal_rounds_report_forward_within_repair():
    """Two rounds, each running segment, deform and mold again, report as one
    repair stage: after the first build (mold at 100%) the overall percent
    only rises, and stays below the export that follows."""
    from pipeline.progress import within_rounds

    seen = []
    for k in range(2):
        rp = within_rounds(lambda s, f, m: seen.append((s, f, m)), "repair", k, 2)
        for stage in ("segment", "deform", "mold"):
            for f in (0.0, 0.5, 1.0):
                rp(stage, f, "working")
    assert {s for s, _, _ in seen} == {"repair"} and seen[0][2].startswith("round 1/2: segment")
    seq = [overall_percent(s, 100 * f) for s, f, _ in seen]
    assert seq == sorted(seq)
    assert overall_percent("mold", 100.0) <= seq[0] and seq[-1] <= overall_percent("export", 0.0)


def test_deviation_repair_passes_report_forward_within_deform():
    """The deviation repair's passes (a deformation, then per round a labeling
    and a deformation) report within the deform stage: the overall percent
    only rises from the first labeling's end to the mold stage."""
    from pipeline.run import _pass_progress

    seen = []
    events = [("deform", 0.0), ("deform", 1.0)]  # the first pass: the deformation only
    for k in range(3):
        p = _pass_progress(lambda s, f, m: seen.append((s, f, m)), k, 2)
        for stage, f in events:
            p(stage, f, "working")
        events = [("segment", 0.0), ("segment", 1.0), ("deform", 0.0), ("deform", 1.0)]
    assert {s for s, _, _ in seen} == {"deform"} and seen[0][2].startswith("pass 1/3: deform")
    seq = [overall_percent(s, 100 * f) for s, f, _ in seen]
    assert seq == sorted(seq)
    assert overall_percent("segment", 100.0) <= seq[0] and seq[-1] <= overall_percent("mold", 0.0)
