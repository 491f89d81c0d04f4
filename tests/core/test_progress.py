"""Progress lines where no terminal shows rich's live bar (logs, nohup, CI)."""
import io

from rich.console import Console
from rich.progress import Progress

from rpo_framework.progress import LineProgress, progress


def _log_console() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, force_terminal=False, width=200), buf


def test_a_terminal_gets_rich_progress_and_a_log_gets_lines():
    term = Console(file=io.StringIO(), force_terminal=True)
    assert isinstance(progress(console=term), Progress)
    con, _ = _log_console()
    assert isinstance(progress(console=con), LineProgress)


def test_lines_are_throttled_and_the_last_state_is_printed():
    con, buf = _log_console()
    with progress(console=con, every_s=3600) as prog:
        bar = prog.add_task("trials", total=10, info="")
        for k in range(1, 8):
            prog.update(bar, completed=k, info=f"GAT {k}/{k}")
    lines = buf.getvalue().splitlines()
    # the first update prints at once, the next ones wait for every_s, the exit prints the last state
    assert len(lines) == 2, lines
    assert lines[0].startswith("trials: 1/10 (10 %) GAT 1/1 · ")
    assert lines[1].startswith("trials: 7/10 (70 %) GAT 7/7 · ") and "left" in lines[1]


def test_a_completed_task_prints_once_and_unlogged_tasks_stay_silent():
    con, buf = _log_console()
    with progress(console=con, every_s=0) as prog:
        epochs = prog.add_task("joint_mask grasp_reorient", total=2, info="")
        batches = prog.add_task("  batches", total=3, info="", log=False)
        for e in (1, 2):
            prog.reset(batches, total=3, description=f"  epoch {e}", info="")
            for _ in range(3):
                prog.update(batches, advance=1, info="loss 0.1")
            prog.update(epochs, advance=1, info=f"val {0.5 / e:.2f}")
    lines = buf.getvalue().splitlines()
    assert [ln.split(" · ")[0] for ln in lines] == ["joint_mask grasp_reorient: 1/2 (50 %) val 0.50",
                                                    "joint_mask grasp_reorient: 2/2 (100 %) val 0.25"]
    assert "left" not in lines[1] and "batches" not in buf.getvalue()


def test_updates_after_completion_do_not_repeat_the_final_line():
    con, buf = _log_console()
    with progress(console=con, every_s=3600) as prog:
        bar = prog.add_task("grasp_reorient: kept", total=3, info="")
        prog.update(bar, completed=3, info="attempts 10")
        for k in (11, 12, 13):  # datagen keeps reporting while its last shards end
            prog.update(bar, completed=3, info=f"attempts {k}")
    lines = buf.getvalue().splitlines()
    # the completion line, then the last state once at exit
    assert [ln.split(" · ")[0] for ln in lines] == ["grasp_reorient: kept: 3/3 (100 %) attempts 10",
                                                    "grasp_reorient: kept: 3/3 (100 %) attempts 13"]
