"""The files of `sprayarm tune` (sim.tune): params.yaml (the tuned set as a site file),
tune.json and report.html (the optimisation history and the parameter importances as
plotly figures with the library inlined, no network; the held-out figures)."""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sprayarm.runtime.parameters import SITE_FORMAT, HostParameters
from sprayarm.sim.output import write_summary

if TYPE_CHECKING:
    from sprayarm.sim.tune import TuneProblem

_STYLE = (
    "<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}"
    "td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}th{background:#eee}</style>"
)


def site_text(parameters: HostParameters, names: tuple[str, ...], description: str) -> str:
    """A site file (docs/parameters.md) setting `names` of `parameters` (and the method),
    every number written exactly (repr of its value in the edge unit)."""
    lines = [f"format: {SITE_FORMAT}", "name: tuned", f"description: {_quoted(description)}", "parameters:"]
    lines.append(f"  method: {parameters.choice('method')}")
    for name in names:
        spec = parameters.spec(name)
        value = parameters[name]

        def entry(number: float, unit: str = spec.edge_unit, factor: float = spec.edge_factor) -> str:
            text = repr(float(number) / factor)
            return _quoted(f"{text} {unit}") if unit else text

        if isinstance(value, tuple):
            lines.append(f"  {spec.key}: [{', '.join(entry(v) for v in value)}]")
        else:
            lines.append(f"  {spec.key}: {entry(float(value))}")
    lines.append("...")  # the end marker: a file cut off in its transfer is refused
    return "\n".join(lines) + "\n"


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_outputs(
    out_dir: Path, results: dict[str, Any], study: Any, tuned: HostParameters, problem: TuneProblem
) -> None:
    """params.yaml, tune.json and report.html into out_dir (the journal is there already)."""
    from sprayarm.sim.tune import TUNED

    description = (
        f"sprayarm tune --method {problem.method}: best of {len(results['trials'])} trials"
        f" (trial {results['best_trial']}), seed {problem.seed}, on {', '.join(results['split']['training'])}"
    )
    (out_dir / "params.yaml").write_text(
        site_text(tuned, TUNED[problem.method], description), encoding="utf-8"
    )
    results["importances"] = importances(study)
    write_summary(results, out_dir / "tune.json")
    (out_dir / "report.html").write_text(report_html(results, study), encoding="utf-8")


def importances(study: Any) -> dict[str, float] | None:
    """optuna.importance.get_param_importances of the study, None when it has too few
    distinct finished trials to tell."""
    import optuna

    finished = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(finished) < 2 or len({t.value for t in finished}) < 2:
        return None
    try:
        found = optuna.importance.get_param_importances(study)
    except (ValueError, RuntimeError):  # e.g. no parameter varies
        return None
    return {name: float(value) for name, value in found.items()}


def report_html(results: dict[str, Any], study: Any) -> str:
    """report.html: the held-out table, the optimisation history, the importances."""
    import optuna.visualization as vis

    history = vis.plot_optimization_history(study)
    history.update_layout(title="optimisation history (objective of each trial, lower is better)")
    parts = [history.to_html(full_html=False, include_plotlyjs=True, div_id="history")]
    if results.get("importances"):
        figure = vis.plot_param_importances(study)
        figure.update_layout(title="parameter importances (optuna.importance.get_param_importances)")
        parts.append(figure.to_html(full_html=False, include_plotlyjs=False, div_id="importances"))
    else:
        parts.append("<p>Parameter importances: too few finished trials with different objectives.</p>")
    title = f"sprayarm tune --method {html.escape(results['method'])}"
    return (
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title>{_STYLE}</head><body>'
        f"<h1>{title}</h1>{_summary_table(results)}{''.join(parts)}{_parameter_table(results)}</body></html>"
    )


def _number(value: Any) -> str:
    return "-" if value is None else f"{value:.4g}"


def _summary_table(results: dict[str, Any]) -> str:
    split = results["split"]
    rows = [
        ("training", ", ".join(split["training"]), results["training_objective_default"],
         results["training_objective_tuned"]),
        ("held out", ", ".join(split["held_out"]) or "none", results["held_out_objective_default"],
         results["held_out_objective_tuned"]),
    ]  # fmt: skip
    body = "".join(
        f"<tr><td>{kind}</td><td>{html.escape(names)}</td><td>{_number(d)}</td><td>{_number(t)}</td></tr>"
        for kind, names, d, t in rows
    )
    held = results["held_out"]
    runs = ""
    if held["default"] is not None:
        pairs = zip(held["default"]["runs"], held["tuned"]["runs"], strict=True)
        runs = "".join(
            f"<tr><td>{html.escape(d['scenario'])}</td><td>{d['speed_m_s']:g}</td>"
            f"<td>{_number(d['objective'])}</td><td>{_number(t['objective'])}</td></tr>"
            for d, t in pairs
        )
        runs = (
            "<h2>held-out runs</h2><table><tr><th>scenario</th><th>speed [m/s]</th><th>default</th>"
            f"<th>tuned</th></tr>{runs}</table>"
        )
    speeds = ", ".join(f"{v:g}" for v in split["speeds_m_s"])
    return (
        f"<p>{html.escape(results['objective']['definition'])}; speeds {speeds} m/s; {len(results['trials'])}"
        f" trials, seed {results['seed']}, best trial {results['best_trial']}.</p>"
        "<table><tr><th>set</th><th>scenarios</th><th>objective, defaults</th><th>objective, tuned</th></tr>"
        f"{body}</table>{runs}"
    )


def _parameter_table(results: dict[str, Any]) -> str:
    rows = "".join(
        f"<tr><td>{html.escape(d['name'])}</td><td>{d['low']:.4g}</td><td>{d['high']:.4g}</td>"
        f"<td>{d['default']:.4g}</td><td>{_number(_best(results, d['name']))}</td></tr>"
        for d in results["search_space"]
    )
    return (
        "<h2>search space (log-uniform, SI) and the best set</h2><table><tr><th>parameter</th><th>low</th>"
        f"<th>high</th><th>default</th><th>best</th></tr>{rows}</table>"
    )


def _best(results: dict[str, Any], name: str) -> float | None:
    best = next((t for t in results["trials"] if t["number"] == results["best_trial"]), None)
    return None if best is None else best["values"].get(name)
