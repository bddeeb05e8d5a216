"""Numbers as the reports print them: one formatter, and the paper's deployment table."""
from __future__ import annotations


def fmt(value: float | None, digits: int = 2) -> str:
    """A number with ``digits`` decimals, or an em dash where there is none."""
    return "—" if value is None else f"{value:.{digits}f}"


def safety_cell(m: dict) -> str:
    """A deployment's guard: ``heading``, ``none`` or ``model (N)`` with the filter's N interventions; "—" for
    a classical controller (and deployments from before it was recorded)."""
    mode = m.get("safety")
    if mode is None:
        return "—"
    return f"model ({m.get('interventions', 0)})" if mode == "model" else mode


def format_table(rows: list[tuple[str, dict]], title: str = "") -> str:
    """Markdown table in the paper's layout (t_min, t_max, t_mu, sigma, n_bound, T), with n_filter (the
    heading-filter stops; "—" for deployments from before they were counted) and the safety setting of a
    learned policy's deployment (:func:`safety_cell`)."""
    lines = [title] if title else []
    lines += ["| Ctrl. | t_min [s] | t_max [s] | t_μ [s] | σ [s] | n_bound | n_filter | n_laps | T [min] | verdict | safety |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in rows:
        n_filter = m.get("n_filter")
        lines.append(f"| {name} | {fmt(m['t_min'])} | {fmt(m['t_max'])} | {fmt(m['t_mean'])} | {fmt(m['sigma'], 3)} | "
                     f"{m['n_bound']} | {'—' if n_filter is None else n_filter} | {m['n_laps']} | "
                     f"{fmt(m.get('T_min'), 1)} | {m.get('verdict', '')} | {safety_cell(m)} |")
    return "\n".join(lines)
