#!/usr/bin/env python
"""Write ``models/README.md`` (the model card) from the trained run folders.

Every ``models/<variant>/<skill>/best.json`` and ``models/wide/<variant>/<skill>/best.json``
(written by ``rpo train``) gives one row:
the data it was trained on (skill, samples, objects, manifest hash), the epochs, the
validation losses of the kept weights and the commands that reproduce the file.

    python models/make_card.py [--epochs 30 --patience 5]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent

HEADER = """# Shipped models

Learned skill samplers trained by `rpo train` on data the project generated with
`rpo datagen` (real skill executions in pybullet, labelled from what happened: see
`docs/learning.md`). The sampler plugins `gat_cvae` (variants `joint_mask`, `indep_mask`,
`joint_trans`) and `pointnet_cvae` load `models/<variant>/<skill>/best.json` by default
(`$RPO_MODELS_DIR` overrides the folder). Each run folder holds the weights
(`best.safetensors`: tensors only, nothing executable; their sha256 is in the card), their
card `best.json` (variant, hyper-parameters, dataset manifest hash, code version, split,
losses), the per-epoch losses `history.csv` and their plot `loss.png`.

Left-arm models are trained on the right arm's data mirrored through the x-z plane
(`rpo train --skill pull_left --data data/pull_right` does it; `docs/learning.md`,
"Mirror-symmetric skills").

**Status (2026-12-25).** Two rounds of data live side by side:
- **v3** (`datasets/<skill>_v3/`, compact, in the repository; cuboid sides 5–17 cm, the
  robot's convex-hull collision model, the oracle's full-circle palm angles, pulls to any
  yaw, grasp-reorients about every grasp axis: rolls, pitches and the few feasible flips;
  `datasets/README.md`). Every `joint_mask` model is trained on it with `--patience 6`:
  grasp_reorient (10,000 samples), pull_right and push_right (6,000; the left ones mirrored),
  pick_place (6,000, fine-tuned from the grasp-reorient model with `--init-from`). The
  ablation variants are on v3 too, for grasp_reorient and push_right (the two skills of the
  paper's ablations): `indep_mask/grasp_reorient` (stopped by hand for time after 36
  epochs, its best at 35, still improving), `joint_trans/grasp_reorient` (stopped early),
  `indep_mask`, `joint_trans` and `pointnet` push_right (stopped by `--patience 6`) and
  `pointnet/grasp_reorient`: 51 epochs at the default learning rate (stopped by hand for
  time, its best at 51 and still improving: val total 0.307; that run's losses are in
  `history-first-run.csv`), then 24 more from those weights at `--lr 0.0005`
  (`--init-from models/pointnet/grasp_reorient`, stopped by hand for time, best at 24:
  val total 0.241 against 0.18 for the GAT joint mask, its mask loss 0.047 against 0.02). The ablation trainings each ran on one core of this 2-core machine
  (`OMP_NUM_THREADS=1 taskset -c N rpo train ...`): PointNet++ about 60 s an epoch on
  push_right and 75-100 s on grasp_reorient, the GAT variants 20-160 s (`seconds` in each
  `history.csv`; the slow ones shared the machine with data generation or evaluation).
- **First round** (`data/<skill>`, 3,000 samples of 5–10 cm cuboids, pitch-like
  grasp-reorients, pulls within ±45°; their manifests are `datasets/<skill>.manifest.json`):
  the rows whose data column names no `_v3` dataset, and `wide/`.

**`wide/`.** First-round grasp-reorient and pick-place `joint_mask` models trained on their
3,000 samples plus a supplementary dataset of larger cuboids (sides 5–17 cm; 450 and 500
samples). No shipped task uses them any more (`tasks/bookshelf.yaml` named
`wide/joint_mask/pick_place` until pick-place had v3 data); they stay for comparison. That
pick-place model is fine-tuned from the wide grasp-reorient one (`rpo train --init-from`,
same architecture): trained from scratch, every pick-place run stalled at a
contact-orientation loss of 0.09 (palm normals about 25 deg off, near the mean of the
data's), and the fine-tuned one reaches 0.03 and val total 0.115 (from 0.196).

The validation losses of v3 models are not comparable with the first round's: the v3 data
are more varied (the grasp-reorient contacts' orientation loss stays near 0.03, palms
about 20 deg off on average, because a face pair admits palm angles all round the circle).

Validation losses are on objects held out of training (split by object, 10%); they are
the loss terms of `rpo_framework.learning.losses` (positions: MSE in m^2, orientations:
1 - <q, q_hat>^2, mask: BCE) with the posterior mean as latent.

"""


def rows(root: Path) -> list[dict]:
    out = []
    for card in sorted([*root.glob("*/*/best.json"), *root.glob("wide/*/*/best.json")]):
        c = json.loads(card.read_text())
        run = card.parent
        hist = list(csv.DictReader((run / "history.csv").open())) if (run / "history.csv").exists() else []
        size = (run / c["weights"]).stat().st_size
        m = c.get("metrics", {})
        out.append({
            "variant": c["model"]["variant"], "skill": c["skill"], "cls": c["model"]["class"],
            "params": c.get("parameters"), "size_mb": size / 1e6, "epochs": len(hist), "best": c.get("epoch"),
            "data": c["dataset"], "m": m, "seconds": sum(float(h.get("seconds", 0) or 0) for h in hist),
            "folder": run.relative_to(root).as_posix(), "patience": c.get("training", {}).get("patience"),
            "init_from": c.get("training", {}).get("init_from"), "lr": c.get("training", {}).get("lr"),
        })
    return out


def data_name(d: dict) -> str:
    if d.get("datasets"):  # several folders
        return " + ".join(Path(x["path"]).name for x in d["datasets"])
    return Path(d["path"]).name if d.get("path") else d["source_skill"]


def data_folder(name: str) -> str:
    """Where dataset ``name`` lives: the compact in-repository copy ``datasets/<name>/`` when
    there is one, else the (not shipped) ``data/<name>/`` that ``rpo datagen`` wrote."""
    return f"datasets/{name}" if (HERE.parent / "datasets" / name / "manifest.json").exists() else f"data/{name}"


def manifest(name: str) -> dict:
    """The manifest of dataset ``name``: the compact in-repository copy's
    (``datasets/<name>/``), else the data folder's, else the manifest shipped alone in
    ``datasets/`` (the first-round data folders are not in the repository)."""
    for path in (HERE.parent / "datasets" / name / "manifest.json", HERE.parent / "data" / name / "manifest.json",
                 HERE.parent / "datasets" / f"{name}.manifest.json"):
        if path.exists():
            return json.loads(path.read_text())
    raise SystemExit(f"no manifest for dataset {name!r}: none of datasets/{name}/manifest.json, "
                     f"data/{name}/manifest.json, datasets/{name}.manifest.json exists")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=30, help="--epochs the runs were trained with")
    ap.add_argument("--patience", type=int, default=5, help="--patience the runs were trained with")
    args = ap.parse_args()
    rs = rows(HERE)
    lines = [HEADER, "## Models\n",
             "| folder | model | skill | data (samples / objects) | epochs (best) | val total | val T_o pos / ori "
             "| val T_pc pos / ori | val mask | parameters | size |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rs:
        d, m = r["data"], r["m"]
        refl = " mirrored" if d.get("reflected") else ""
        mask = f"{m['val_mask']:.3f}" if m.get("val_mask") else "-"
        lines.append(
            f"| `{r['folder']}` | {r['cls']} {r['variant']} | {r['skill']} | {data_name(d)}{refl} "
            f"({d['samples']} / {d['objects']}) | {r['epochs']} ({r['best']}) | {m.get('val_total', float('nan')):.4f} "
            f"| {m.get('val_T_o_pos', float('nan')):.2e} / {m.get('val_T_o_ori', float('nan')):.4f} "
            f"| {m.get('val_T_pc_pos', float('nan')):.2e} / {m.get('val_T_pc_ori', float('nan')):.4f} | {mask} "
            f"| {r['params']:,} | {r['size_mb']:.1f} MB |")
    total = sum(r["size_mb"] for r in rs)
    lines += ["", f"Total size of the weights: {total:.1f} MB.", "", "## Datasets\n",
              "| dataset | samples | objects | manifest sha256 |", "|---|---|---|---|"]
    seen = {}
    for r in rs:
        d = r["data"]
        for part in d.get("datasets") or [{**d, "path": d.get("path") or f"data/{d['source_skill']}"}]:
            name = Path(part["path"]).name  # the largest version of a dataset that grew
            if name not in seen or part["samples"] > seen[name]["samples"]:
                seen[name] = part
    for name, d in sorted(seen.items()):
        lines.append(f"| `{data_folder(name)}` | {d['samples']} | {d['objects']} | `{d['manifest_sha256']}` |")
    lines += ["", "## Reproducing\n", "Data (per skill; `datasets/<skill>.manifest.json` are their manifests):", "",
              "```"]
    for name, d in sorted(seen.items()):
        skill, extra = name, ""
        man = manifest(name)
        if man.get("size_range"):  # its manifest has what made it
            skill = man.get("skill", name.removesuffix("_wide"))
            lo, hi = man["size_range"]
            extra = f" --size-range {lo} {hi} --seed {man.get('seed', 0)}" + "".join(
                f" --oracle-set {k}={v}" for k, v in (man.get("oracle_settings") or {}).items())
            extra += " --compact" if man.get("compact") else ""
        lines.append(f"rpo datagen --skill {skill} --samples {d['samples']} --out {data_folder(name)} --workers 2{extra}")
    lines += ["```", "", "Training (one command per file; it writes `models/<variant>/<skill>/`):", "",
              "```"]
    for r in rs:
        model = "pointnet" if r["cls"].startswith("PointNet") else r["variant"]
        note = "" if r["data"]["samples"] >= seen.get(data_name(r["data"]), r["data"])["samples"] else \
            f"   # trained on the first {r['data']['samples']} samples"
        datas = [Path(x["path"]).name for x in r["data"].get("datasets") or []] or [data_name(r["data"])]
        out = f" --out models/{r['folder']}" if r["folder"].startswith("wide/") else ""
        if r["init_from"]:  # fine-tuned from another model of this folder
            src = Path(r["init_from"]["path"]).as_posix()
            out += f" --init-from {src if src.startswith('models/') else 'models/' + src}"
        if r["lr"] is not None and abs(float(r["lr"]) - 1e-3) > 1e-12:  # rpo train's default learning rate
            out += f" --lr {r['lr']:g}"
        lines.append(f"OMP_NUM_THREADS=1 rpo train --skill {r['skill']} --model {model} "
                     + " ".join(f"--data {data_folder(x)}" for x in datas)
                     + f"{out} --epochs {max(args.epochs, r['epochs'])} --patience {r['patience'] or args.patience}{note}")
    lines += ["```", "", "Then `python models/make_card.py` rewrites this file.", ""]
    (HERE / "README.md").write_text("\n".join(lines))
    print(f"wrote {HERE / 'README.md'} ({len(rs)} models, {total:.1f} MB)")


if __name__ == "__main__":
    main()
