"""``rpo datagen --inspect DIR``: counts, per-stage success rates and label statistics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import geodesic_angle
from .format import read_manifest, read_shard


def summarize(folder: Path) -> dict[str, Any]:
    """What a dataset folder holds, checked against its manifest's hashes."""
    from .format import sha256_of

    folder = Path(folder)
    man = read_manifest(folder)
    masks, trans, angles, objects, bad = [], [], [], set(), []
    n = 0
    for entry in man["shards"]:
        path = folder / entry["file"]
        if not path.exists() or sha256_of(path) != entry["sha256"]:
            bad.append(entry["file"])
            continue
        a, _ = read_shard(path)
        n += len(a["seed"])
        if len(a["seed"]):
            masks.append(a["mask"].mean(1))
            trans.append(np.linalg.norm(a["T_o"][:, :3, 3], axis=1))
            angles.append([np.degrees(geodesic_angle(np.eye(3), T[:3, :3])) for T in a["T_o"]])
            objects |= set(int(x) for x in a["object_id"])
    st = man.get("stats", {})
    att, prop = max(st.get("attempts", 0), 1), max(st.get("proposals", 0), 1)

    def desc(chunks):
        v = np.concatenate(chunks) if chunks else np.zeros(0)
        return {"mean": float(v.mean()) if v.size else None, "min": float(v.min()) if v.size else None,
                "max": float(v.max()) if v.size else None}

    return {
        "skill": man["skill"], "samples": n, "shards": len(man["shards"]), "objects": len(objects),
        "attempts": st.get("attempts", 0), "proposals": st.get("proposals", 0),
        "feasible_rate": st.get("feasible", 0) / prop,
        "execution_success_rate": st.get("succeeded", 0) / max(st.get("executed", 0), 1),
        "kept_per_attempt": st.get("kept", 0) / att, "failures": st.get("failures", {}),
        "mask_fraction": desc(masks), "T_o_translation_m": desc(trans), "T_o_rotation_deg": desc(angles),
        "corrupt_or_missing_shards": bad,
        # summed compute time of the shards (one worker's seconds; manifests made before
        # shards recorded it have none)
        "compute_hours": (sum(e["seconds"] for e in man["shards"]) / 3600.0
                          if man["shards"] and all("seconds" in e for e in man["shards"]) else None),
    }
