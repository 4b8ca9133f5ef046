#!/usr/bin/env python3
"""Writes the demo's index.html (scripts/demo.sh): per data set, the PDM Score table of every planner as an HTML
table, a bar chart of the planners' PDMS (inline SVG), the plan pictures of a few scenes inline, and links.

  demo_page.py OUT SET[:TITLE] ...      OUT is the demo folder; each SET has OUT/eval/plan-<SET>-<planner>/summary.csv
                                        for the baselines and, for ReWAM, OUT/eval/rewam-<SET>-{none,default}/
                                        summary.csv and OUT/pictures/rewam-<SET>-default/*.svg
Standard library only.
"""
import csv
import html
import os
import sys

PLANNERS = [("human", "human log"), ("constant_velocity", "constant velocity"), ("idm", "IDM"),
            ("pdm_closed", "PDM-Closed"), ("rewam-{set}-none", "ReWAM raw"), ("rewam-{set}-default", "ReWAM refined")]
COLUMNS = [("nc", "NC"), ("dac", "DAC"), ("ddc", "DDC"), ("ttc", "TTC"), ("ep", "EP"), ("comfort", "C"),
           ("pdms", "PDMS")]
PICTURES = 4


def read_summary(path):
    if not os.path.exists(path):
        return None
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return rows


def table(out, name):
    head = "".join(f"<th>{c}</th>" for _, c in COLUMNS)
    lines = [f"<table><tr><th>planner</th><th>scenes</th>{head}</tr>"]
    bars = []
    for key, label in PLANNERS:
        folder = key.format(set=name) if "{set}" in key else f"plan-{name}-{key}"
        rows = read_summary(os.path.join(out, "eval", folder, "summary.csv"))
        if not rows:
            continue
        row = next(r for r in rows if r["by"] == "all")
        cells = "".join(
            f"<td>{100 * float(row[k]):.2f}</td>" if k == "pdms" else f"<td>{float(row[k]):.3f}</td>" for k, _ in COLUMNS)
        link = f'<a href="eval/{folder}/summary.md">{html.escape(label)}</a>'
        lines.append(f"<tr><td>{link}</td><td>{row['scenes']}</td>{cells}</tr>")
        bars.append((label, 100 * float(row["pdms"])))
    lines.append("</table>")
    return "\n".join(lines), bars


def groups_table(out, name):
    """PDMS per interaction group for every planner."""
    per = {}
    order = ["None", "Weak", "Medium", "Strong", "Critical"]
    for key, label in PLANNERS:
        folder = key.format(set=name) if "{set}" in key else f"plan-{name}-{key}"
        rows = read_summary(os.path.join(out, "eval", folder, "summary.csv"))
        if rows:
            per[label] = {r["value"]: r for r in rows if r["by"] == "group"}
    if not per:
        return ""
    present = [g for g in order if any(g in v for v in per.values())]
    share = next(iter(per.values()))
    head = "".join(f"<th>{g}<br><small>{share[g]['scenes'] if g in share else 0} scenes</small></th>" for g in present)
    lines = [f"<table><tr><th>PDMS by interaction group</th>{head}</tr>"]
    for label, groups in per.items():
        cells = "".join(f"<td>{100 * float(groups[g]['pdms']):.2f}</td>" if g in groups else "<td></td>" for g in present)
        lines.append(f"<tr><td>{html.escape(label)}</td>{cells}</tr>")
    lines.append("</table>")
    return "\n".join(lines)


def bar_chart(bars, lo=50.0):
    if not bars:
        return ""
    width, row, left = 640, 26, 150
    height = row * len(bars) + 30
    scale = (width - left - 60) / (100.0 - lo)
    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="sans-serif" '
           'font-size="13">']
    for tick in range(int(lo), 101, 10):
        x = left + (tick - lo) * scale
        svg.append(f'<line x1="{x:.1f}" y1="0" x2="{x:.1f}" y2="{height - 20}" stroke="#ddd"/>')
        svg.append(f'<text x="{x:.1f}" y="{height - 5}" text-anchor="middle" fill="#555">{tick}</text>')
    for i, (label, value) in enumerate(bars):
        y = i * row + 4
        w = max(0.0, (value - lo) * scale)
        colour = "#3b7dd8" if label.startswith("ReWAM") else "#9aa5b1"
        svg.append(f'<text x="{left - 8}" y="{y + 15}" text-anchor="end">{html.escape(label)}</text>')
        svg.append(f'<rect x="{left}" y="{y}" width="{w:.1f}" height="{row - 8}" fill="{colour}"/>')
        svg.append(f'<text x="{left + w + 5:.1f}" y="{y + 15}">{value:.2f}</text>')
    svg.append("</svg>")
    return "\n".join(svg)


def pictures(out, name):
    folder = os.path.join(out, "pictures", f"rewam-{name}-default")
    if not os.path.isdir(folder):
        return ""
    svgs = sorted(f for f in os.listdir(folder) if f.endswith(".svg"))
    if not svgs:
        return ""
    step = max(1, len(svgs) // PICTURES)
    chosen = svgs[::step][:PICTURES]
    imgs = "".join(f'<figure><img src="pictures/rewam-{name}-default/{f}" width="560">'
                   f"<figcaption>{html.escape(f[:-4])}</figcaption></figure>" for f in chosen)
    return (f'<div style="display:flex;flex-wrap:wrap">{imgs}</div>'
            f'<p><a href="pictures/rewam-{name}-default/index.html">all {len(svgs)} refined plan pictures</a> | '
            f'<a href="pictures/rewam-{name}-none/index.html">raw plans</a> | '
            f'<a href="pictures/{name}/index.html">scenes</a></p>')


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = sys.argv[1]
    parts = ['<!doctype html><meta charset="utf-8"><title>rewam demo</title>',
             "<style>body{font-family:sans-serif;margin:24px}table{border-collapse:collapse;margin:8px 0}"
             "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}td:first-child,th:first-child"
             "{text-align:left}figure{margin:6px}figcaption{font-size:12px;color:#555}</style>",
             "<h1>rewam: ReWAM plan-and-refine with the PDM Score</h1>",
             "<p>NAVSIM v1.1 PDM Score of the logged human drive, three baselines and ReWAM (the shipped model, "
             "raw and refined) on each data set. Per-scene scores, the interaction groups and the logs are linked "
             "below each table. The bundled real recordings belong to the train split of the project's NGSIM "
             "splits (data/ngsim-sample/README.md), and the shipped model was trained on that split, so ReWAM's "
             "scores on them are in-sample: the held-out figures (the real test split, per level and "
             "interaction group, with the default learned selection) are in "
             "benchmarks/results/selection-learned-2026-12-22.md.</p>"]
    for spec in sys.argv[2:]:
        name, _, title = spec.partition(":")
        t, bars = table(out, name)
        parts.append(f"<h2>{html.escape(title or name)}</h2>")
        parts.append(t)
        parts.append(bar_chart(bars))
        parts.append(groups_table(out, name))
        parts.append(pictures(out, name))
    parts.append('<h2>Logs</h2><p><a href="summary.txt">data summaries and baseline scores</a> | '
                 '<a href="plan-summary.txt">plan-and-refine scores and times</a></p>')
    tmp = os.path.join(out, "index.html.tmp")
    with open(tmp, "w") as f:
        f.write("\n".join(parts) + "\n")
    os.replace(tmp, os.path.join(out, "index.html"))


if __name__ == "__main__":
    main()
