"""The thesis's published figures (SPEC §13), shipped with the package, and what follows from them.

The closed-loop figures of Tables 8.1–8.4 are the mean proxemic metric over the
thesis's test episodes; the thesis gives no intervals and no contact counts.
Because its expert (a person at a joystick) and ours (a privileged planner) are
different, absolute metrics of the two simulators do not compare; the
comparable figure is each controller's *share of its own expert's metric*
(:func:`thesis_ratio_to_expert`).
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

__all__ = ["THESIS_METHOD_MODEL", "thesis_closed_loop", "thesis_figures", "thesis_ratio_to_expert"]

#: Tables that give the closed-loop metric of each environment type.
CLOSED_LOOP_TABLES = ("table_8_1_metric_A_B", "table_8_2_metric_D", "table_8_3_metric_L_M_C",
                      "table_8_4_metric_Lab")  # fmt: skip
#: The thesis's best learned policy on every type of Tables 8.1–8.4: the 3-layer network.
THESIS_METHOD_MODEL = "mlp3"


def thesis_figures() -> dict[str, Any]:
    """The thesis's tables as ``{table key: {row: {column: value}}}`` (see ``data/``)."""
    text = resources.files("nasfm").joinpath("data/thesis_figures.json").read_text()
    return json.loads(text)


def thesis_closed_loop() -> dict[str, dict[str, float]]:
    """``{row: {env_type: metric}}`` over Tables 8.1–8.4; row ``best learned`` added."""
    figs = thesis_figures()
    rows: dict[str, dict[str, float]] = {}
    for key in CLOSED_LOOP_TABLES:
        for model, per_type in figs[key].items():
            rows.setdefault(model, {}).update(per_type)
    learned = [m for m in rows if m != "expert"]
    types = rows["expert"].keys()
    rows["best learned"] = {t: max(rows[m][t] for m in learned) for t in types}
    return rows


def thesis_ratio_to_expert(model: str = THESIS_METHOD_MODEL) -> dict[str, float]:
    """``{env_type: thesis metric of model / thesis metric of its expert}``.

    E.g. the 3-layer policy on A: 0.7935 / 0.9236 = 0.859.
    """
    rows = thesis_closed_loop()
    return {t: rows[model][t] / rows["expert"][t] for t in rows["expert"]}
