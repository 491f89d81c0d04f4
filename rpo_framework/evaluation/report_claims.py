"""The paper's claims checked against measured rows, for ``rpo eval report``.

The role a sampler's row stands for in the paper (:func:`multistep_role`,
:func:`single_step_role`), the verdict on each claim (:func:`claims`) and the small
formatting helpers the report's tables share with it.
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

from . import paper
from .problems import SKELETONS


# ----------------------------------------------------------------------------- roles

def multistep_role(row: dict[str, Any]) -> str | None:
    """``learned`` (gat_cvae, joint mask: the paper's method), ``heuristic`` or None."""
    name, variant = row.get("sampler_name"), (row.get("settings") or {}).get("variant")
    if name == "gat_cvae" and variant in (None, "joint_mask"):
        return "learned"
    if name == "heuristic":
        return "heuristic"
    return None


def single_step_role(row: dict[str, Any]) -> str | None:
    """The Fig. 4 row a single-step sampler stands for (``gat_joint_mask``,
    ``gat_indep_mask``, ``gat_joint_trans``, ``pointnet``, ``heuristic``) or None."""
    name, variant = row.get("sampler"), (row.get("settings") or {}).get("variant")
    if name == "gat_cvae":
        return {None: "gat_joint_mask", "joint_mask": "gat_joint_mask", "indep_mask": "gat_indep_mask",
                "joint_trans": "gat_joint_trans"}.get(variant)
    if name == "pointnet_cvae":
        return "pointnet"
    if name == "heuristic":
        return "heuristic"
    return None


# ---------------------------------------------------------------------------- claims

def _p(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def _rate_ci(rate: float | None, ci: Sequence[float], n: int) -> str:
    return f"{_p(rate)} [{100 * ci[0]:.0f}–{100 * ci[1]:.0f}] (n={n})"


def _signed(x: float) -> str:
    return f"{round(x, 1) + 0.0:+.1f}"  # no "-0.0"


def _apart(a_ci: Sequence[float], b_ci: Sequence[float]) -> bool:
    return a_ci[0] > b_ci[1] or b_ci[0] > a_ci[1]


def _first(rows: Iterable[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()):
            return r
    return None


def claims(ms_rows: Sequence[dict[str, Any]], single_rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each of the paper's claims: ``{claim, verdict, numbers, rule}``; the verdict is
    ``holds``, ``does not hold`` or ``not measured``.

    * single-step orderings (:data:`~rpo_framework.evaluation.paper.SINGLE_STEP_CLAIMS`):
      the better row's success rate is above the worse one's on every skill of the claim
      where both were measured;
    * learned > heuristic, multi-step: on cuboids without noise, the learned sampler's
      plan-found rate (the paper's metric) is above the heuristic's on every skeleton
      where both were measured (success after execution given with it);
    * robustness to noise: the learned sampler's plan-found rate *and* success after
      execution with noise are at most :data:`~rpo_framework.evaluation.paper.
      NOISE_TOLERANCE_POINTS` points below those without, on every skeleton measured
      both ways.

    Where the 95% Wilson intervals of a comparison are apart, the numbers say so."""
    out = []
    for name, better, worse, skills, says in paper.SINGLE_STEP_CLAIMS:
        parts, ok = [], []
        for skill in skills:
            rs = [r for r in single_rows if r["skill"] == skill]
            b = next((r for r in rs if single_step_role(r) == better), None)
            w = next((r for r in rs if single_step_role(r) == worse), None)
            if b is None or w is None or b["success_rate"] is None or w["success_rate"] is None:
                continue
            holds = b["success_rate"] > w["success_rate"]
            ok.append(holds)
            extra = ""
            if name == "joint > indep":
                extra = f"; feasible within 15: {_p(b.get('feasible_rate'))} vs {_p(w.get('feasible_rate'))}"
            parts.append(f"{skill}: {b['label']} {_rate_ci(b['success_rate'], b['success_ci95'], b['trials'])} vs "
                         f"{w['label']} {_rate_ci(w['success_rate'], w['success_ci95'], w['trials'])}"
                         f"{' (intervals apart)' if _apart(b['success_ci95'], w['success_ci95']) else ' (intervals overlap)'}"
                         f"{extra}")
        verdict = "not measured" if not ok else ("holds" if all(ok) else "does not hold")
        out.append({"claim": name, "verdict": verdict, "numbers": "; ".join(parts) or "no single-step rows of both samplers",
                    "rule": f"single-step success of {better} above {worse} on {', '.join(skills)} (where measured); "
                            f"the paper: {says}"})
    # multi-step: learned > heuristic
    parts, ok = [], []
    base = [r for r in ms_rows if r["shape"] == "cuboid" and not r["noise"]]
    for sk in SKELETONS:
        le = next((r for r in base if r["skeleton"] == sk and multistep_role(r) == "learned"), None)
        he = next((r for r in base if r["skeleton"] == sk and multistep_role(r) == "heuristic"), None)
        if le is None or he is None:
            continue
        ok.append(le["plan_found_rate"] > he["plan_found_rate"])
        parts.append(f"{sk}: plan found {_rate_ci(le['plan_found_rate'], le['plan_found_ci95'], le['trials'])} vs "
                     f"{_rate_ci(he['plan_found_rate'], he['plan_found_ci95'], he['trials'])}"
                     f"{' (intervals apart)' if _apart(le['plan_found_ci95'], he['plan_found_ci95']) else ''}, "
                     f"success after execution {_p(le['success_rate'])} vs {_p(he['success_rate'])}")
    out.append({"claim": "learned > heuristic (multi-step)",
                "verdict": "not measured" if not ok else ("holds" if all(ok) else "does not hold"),
                "numbers": "; ".join(parts) or "no multi-step rows of gat_cvae and heuristic on cuboids",
                "rule": "cuboids, no noise: learned (gat_cvae) plan-found rate above the heuristic's on every skeleton "
                        "measured; the paper: 96.9/95.9/86.9 % vs 32.2/70.4/54.3 % (Table 1)"})
    # noise
    parts, ok = [], []
    tol = paper.NOISE_TOLERANCE_POINTS
    for sk in SKELETONS:
        clean = next((r for r in ms_rows if r["shape"] == "cuboid" and not r["noise"] and r["skeleton"] == sk
                      and multistep_role(r) == "learned"), None)
        noisy = next((r for r in ms_rows if r["shape"] == "cuboid" and r["noise"] and r["skeleton"] == sk
                      and multistep_role(r) == "learned"), None)
        if clean is None or noisy is None:
            continue
        d_plan = 100 * (clean["plan_found_rate"] - noisy["plan_found_rate"])
        d_ok = 100 * (clean["success_rate"] - noisy["success_rate"])
        ok.append(d_plan <= tol and d_ok <= tol)
        parts.append(f"{sk}: plan found {_p(clean['plan_found_rate'])} → {_p(noisy['plan_found_rate'])} with noise "
                     f"({_signed(-d_plan)} points), success {_p(clean['success_rate'])} → {_p(noisy['success_rate'])} "
                     f"({_signed(-d_ok)} points; n={clean['trials']}/{noisy['trials']})"
                     + _no_retry(clean, noisy))
    out.append({"claim": "robust to depth noise",
                "verdict": "not measured" if not ok else ("holds" if all(ok) else "does not hold"),
                "numbers": "; ".join(parts) or "no learned multi-step rows on cuboids both with and without noise",
                "rule": f"learned sampler, cuboids: plan found and success after execution with noise at most {tol:g} "
                        f"points below without, on every skeleton measured; the paper: within 3 points "
                        f"(94.5/95.9/87.9 % vs 96.9/95.9/86.9 %)"})
    return out


def _no_retry(clean: dict, noisy: dict) -> str:
    """The successes that tried no missed step again, with and without noise (where the
    rows have them)."""
    a, b = clean.get("success_no_retry_rate"), noisy.get("success_no_retry_rate")
    if a is None or b is None:
        return ""
    return f", with no retry {_p(a)} → {_p(b)} ({_signed(100 * (b - a))} points)"
