"""How many demonstrations still succeed when replayed open loop in this MuJoCo version.

Also writes a contact sheet (8 frames) per task to ``docs/assets/`` so the demo videos can be
looked at. Needs the demo data: ``HINDEX_DATA_DIR`` (default ``../shared/data``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HINDEX_DATA_DIR", str(REPO.parent / "shared" / "data"))

from hindex_rl import demos  # noqa: E402
from hindex_rl.plots import contact_sheet  # noqa: E402
from hindex_rl.tasks import get_task  # noqa: E402


def main() -> None:
    rows = []
    for task, source in [
        ("door", "human"),
        ("door", "expert"),
        ("hammer", "expert"),
        ("pen", "expert"),
        ("relocate", "expert"),
    ]:
        ds = demos.load(task, source)
        eps = [demos.replay(task, d, render=False) for d in ds]
        goal_steps = np.array([int(e.goal.sum()) for e in eps])
        obs_diff = [float(np.abs(e.states[: len(d)] - d.observations).max()) for e, d in zip(eps, ds, strict=True)]
        spec = get_task(task)
        rows.append(
            {
                "task": task,
                "source": source,
                "demos": len(ds),
                "succeed (rule)": int(sum(e.success for e in eps)),
                "goal on any step": int((goal_steps > 0).sum()),
                "rule": spec.success.describe(),
                "median goal steps": float(np.median(goal_steps)),
                "max abs(obs - stored obs)": max(obs_diff),
            }
        )
        print(rows[-1], flush=True)
    write_results(
        "demo_replay",
        rows,
        "Open-loop demo replay (gymnasium-robotics Adroit v1)",
        notes=[
            "Reset to each demo's stored initial state, step its stored actions.",
            "Goal per step: door hinge > 1.4 rad; hammer nail depth < 0.010; pen orientation "
            "similarity > 0.95; relocate object within 0.1 of target.",
        ],
    )
    assets = REPO / "docs" / "assets"
    for task, source, idx in [
        ("door", "human", 11),
        ("hammer", "expert", 0),
        ("pen", "expert", 0),
        ("relocate", "expert", 0),
    ]:
        ds = demos.load(task, source)
        ep = demos.replay(task, ds[idx], render=True, size=192)
        p = contact_sheet(
            [ep.frames],
            assets / f"demo_{task}.png",
            columns=8,
            labels=[f"{task} {source} demo #{idx} (success={ep.success})"],
        )
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
