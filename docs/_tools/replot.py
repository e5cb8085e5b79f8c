"""Redraw the stored figures of the reproduction report from their JSON summaries.

``python docs/_tools/replot.py docs/figures/full`` rewrites ``fig4.png`` … ``fig8.png`` of that
folder with the current plotting code (titles, cm, legends), without rerunning any experiment.
Fig 3 needs the per-iteration chosen goals of the CSV and is skipped (rerun it to redraw it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchpromp.experiments import figures  # noqa: E402
from torchpromp.experiments.settings import Settings  # noqa: E402

_EXTRA = ("modality_share", "p_intrinsic_overall", "median_abs_margin")


def replot(folder: Path) -> list[Path]:
    written = []
    for name in ("fig4", "fig5", "fig6", "fig7", "fig8"):
        source = folder / f"{name}.json"
        if not source.exists():
            continue
        payload = json.loads(source.read_text())
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in payload["settings"].items()
                  if k in Settings.__dataclass_fields__}
        settings = Settings(**fields)
        summary = [s for s in payload["summary"] if s["metric"] == "task_cost"]
        extra = {k: payload[k] for k in _EXTRA if k in payload}
        fig = figures._figure(settings, [], summary, extra)
        fig.savefig(folder / f"{name}.png", dpi=120)
        plt.close(fig)
        written.append(folder / f"{name}.png")
    return written


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        for path in replot(Path(arg)):
            print(path)
