"""HTML tables of the methods' comparison (the report's summary pages)."""

from __future__ import annotations

import os

import numpy as np

from facedyn._atomic import atomic_path

#: Not facedyn.figures._style's: that module imports matplotlib, which an HTML table does not
#: need (the metrics_summary job would import it for nothing).
PathLike = str | os.PathLike[str]


def _comparison_rows(table, reference: str, wins: str = "wins {} %") -> str:
    """The HTML table of one comparison: a cell per method and metric holding the mean
    [95 % interval], and the difference from the reference with its interval, the reference's
    share of wins (``wins`` formats it) and the reading."""
    import html as _html

    def f(v):
        return "" if not np.isfinite(v) else f"{v:.4g}"

    metrics = list(dict.fromkeys(table["metric"]))
    rows = []
    for method, g in table.groupby("method", sort=False):
        cells = [f"<th>{_html.escape(str(method))}</th>"]
        bym = g.set_index("metric")
        for m in metrics:
            if m not in bym.index:
                cells.append("<td></td>")
                continue
            r = bym.loc[m]
            text = f"{f(r['value'])}<br><small>[{f(r['value_low'])}, {f(r['value_high'])}]</small>"
            if method != reference and np.isfinite(r["diff"]):
                share = wins.format(f(100 * r["reference_wins"]))
                text += (
                    f"<br><small>&Delta; {f(r['diff'])} [{f(r['diff_low'])}, "
                    f"{f(r['diff_high'])}], {reference} {share}"
                    f" ({_html.escape(str(r['reading']) or 'no interval')})</small>"
                )
            cells.append(f"<td>{text}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    head = "".join(f"<th>{_html.escape(m)}</th>" for m in metrics)
    return f"<table border=0><tr><th>method</th>{head}</tr>{''.join(rows)}</table>"


def _html_document(title: str, body: str, out: PathLike) -> None:
    import html as _html

    doc = (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_html.escape(title)}</title>"
        "<style>td,th{padding:2px 6px;text-align:right;font-family:monospace;"
        f"vertical-align:top}}</style></head><body>{body}</body></html>\n"
    )
    with atomic_path(out) as tmp:
        tmp.write_text(doc, encoding="utf-8")


def _comparison_html(table, out: PathLike, reference: str) -> None:
    """One cell per method and metric: mean [95 % interval], and the difference from the
    reference with its interval and the reference's share of wins."""
    import html as _html

    body = (
        "<h3>Every method against the paper's model "
        f"({_html.escape(reference)}): mean over test units [95 % bootstrap interval]; "
        f"&Delta; = method - reference</h3>{_comparison_rows(table, reference)}"
    )
    _html_document("Metrics", body, out)
