"""report.md and report.html from one document: the report's sections as blocks (paragraphs,
lists, tables, charts), rendered to markdown or to one self-contained HTML page.

Order (top down, as a reader wants it): the suite verdicts (where the paper's seeds are
published), the verdict count, one table of every check, per task its chart and details, the
across-task figures, the substitutions that concern this sweep, cost, provenance, and how to read
it. The first line of report.md is a contract (DESIGN.md): scripts
read ``# PAPER / TIER: N replicated / M checks``.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections import defaultdict
from dataclasses import dataclass, field

from reports import variants, versions
from reports.numbers import fmt


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    cls: str = ""


@dataclass
class Section:
    title: str
    blocks: list = field(default_factory=list)
    """str (a paragraph), list[str] (a bullet list), Table, or Chart (a chart by file name)."""
    level: int = 2
    id: str = ""


@dataclass
class Chart:
    name: str
    alt: str


@dataclass
class Video:
    path: str
    """Relative to the tier directory (report.md and report.html sit there)."""
    caption: str


VIDEO_INLINE_BYTES = 1 << 20
"""report.html embeds a video (base64) only up to 1 MiB: a 1000-frame state-task episode is a few
hundred KB; a larger one is linked by its relative path."""
VIDEO_INLINE_TOTAL = 8 << 20
"""...and at most 8 MiB of video inline per report (about 11 MiB as base64); later ones are linked."""


def first_line(report: dict) -> str:
    s = report["summary"]
    return f"# {report['paper']} / {report['tier']}: {s['replicated']} replicated / {s['checks']} checks"


# ----------------------------------------------------------------------------- the steps
def verdict_count(report: dict) -> Section:
    s = report["summary"]
    runs = ", ".join(f"{k} {v}" for k, v in report["runs"].items() if k != "total" and v)
    failed = f" ({s['required_failed']} required not replicated)" if s["required_failed"] else ""
    blocks = [(f"**{s['replicated']} replicated, {s['not_replicated']} not replicated, {s['inconclusive']} "
               f"inconclusive** of {s['checks']} checks{failed}" if s["checks"] else "**No check applies to this "
               "sweep**") + f"; runs: {report['runs']['total']}" + (f" ({runs})." if runs else ".")]
    if report["checks_skipped_budget"]:
        blocks.append(f"{report['checks_skipped_budget']} check{'s' if report['checks_skipped_budget'] != 1 else ''} "
                      f"need a larger budget than this sweep's {fmt(report['budget'])} env steps (action repeat "
                      f"{', '.join(map(str, report['action_repeat']))}) and are not shown.")
    if report["tier"] == "ci":
        blocks.append("The `ci` tier is ours, reduced to fit 2 CPU cores: its expected numbers are measured by us "
                      "(see each source), not the paper's, and its verdicts are not replications of the paper.")
    mixed = versions.warning(report.get("version_mix", {}))
    if mixed:
        blocks.append(f"**warning**: {mixed}.")
    return Section("", blocks, level=0)


SUITE_HEADER = ["arm", "budget", "verdict", "mean P(ours > paper), 90%", "judged against", "tasks", "guards", "reason"]
SUITE_TASK_HEADER = ["task", "seeds", "ours", "paper", "ours - paper [90%]", "P(ours > paper)", "Holm p", "says",
                     "detectable at 80%"]


def _guards_cell(row: dict) -> str:
    g = row.get("guards") or {}
    if not g:
        return "not computed"
    c, t = g["consistency"], g["per_task"]
    return (f"consistency {fmt(c['statistic'], 3)} vs {fmt(c['critical'], 3)}{' **fires**' if c['fires'] else ''}; "
            f"per task {'**fires**: ' + ', '.join(t['tasks']) if t['fires'] else 'none differs'}")


def suite_sections(report: dict) -> list[Section]:
    """The suite verdicts first: per arm and budget over the tier's tasks, then per task what
    each can say (differs, equivalent within the band, or consistent with the smallest
    difference these seeds detect)."""
    rows = report.get("suite") or []
    if not rows:
        return []
    table = []
    for r in rows:
        est = ("none (no task has its seeds)" if r["estimate"] is None else
               f"{r['estimate']:.3f} [{r['interval'][0]:.3f}, {r['interval'][1]:.3f}]")
        table.append([r["arm"], r["budget"], f"**{r['verdict']}**", est,
                      f"inside [{r['margin'][0]:g}, {r['margin'][1]:g}], no guard firing", str(len(r["tasks"])),
                      _guards_cell(r), r["reason"]])
    blocks = [f"Suite rule: {report.get('suite_rule', '')}.", Table(SUITE_HEADER, table, cls="suite")]
    out = [Section("Suite verdicts", blocks, id="suite")]
    for r in rows:
        per = []
        for t in r["tasks"]:
            if t.get("p_beats") is None:
                ours = "none" if t["ours_mean"] is None else fmt(t["ours_mean"])
                per.append([t["task"], f"{t['seeds']} of {t['asked']}", ours, fmt(t["paper_mean"]),
                            "", "", "", f"inconclusive: {t['reason']}", ""])
                continue
            says = t["verdict"] if t["verdict"] != "differs" else "**differs**"
            per.append([t["task"], f"{t['seeds']} of {t['asked']}", fmt(t["ours_mean"]), fmt(t["paper_mean"]),
                        f"{fmt(t['difference'])} [{fmt(t['ci90'][0])}, {fmt(t['ci90'][1])}]", f"{t['p_beats']:.2f}",
                        fmt(t["p_holm"], 3), says, fmt(t["detectable_80"])])
        out.append(Section(f"{r['arm']} @{r['budget']}: per task", [Table(SUITE_TASK_HEADER, per)], level=3,
                           id=f"suite-{r['arm']}-{r['budget']}"))
    return out


def variants_section(report: dict) -> list[Section]:
    """Derived arms (``--set``, ``--arm-file``) against their base arm; nothing when there are none."""
    rows = report.get("variants") or []
    if not rows:
        return []
    table, notes = variants.table(rows)
    return [Section("Derived arms against their base arm", [variants.INTRO, Table(variants.HEADER, table)]
                    + ([notes] if notes else []), id="variants")]


def seed_cell(o: dict) -> str:
    """'3 of 10; missing 3-9; diverged 1'."""
    parts = [f"{o['seeds']} of {o.get('asked', o['seeds'])}"]
    for key, word in (("diverged", "diverged"), ("failed_seeds", "failed"), ("missing", "missing"),
                      ("unfinished", "unfinished")):
        if o.get(key):
            parts.append(f"{word} {', '.join(map(str, o[key]))}")
    return "; ".join(parts)


def judged_cell(row: dict) -> str:
    """What the verdict tested, as the rule used it: the band, margin or threshold."""
    if row.get("judged"):
        return row["judged"]
    if row.get("threshold") is not None:
        return f">= {fmt(row['threshold'])}"
    if row.get("band"):
        return f"[{fmt(row['band'][0])}, {fmt(row['band'][1])}]"
    return fmt(row["expected"]["value"])


def operating_cell(ops: dict | None) -> str:
    """'0.94 / 0.03 (one seed sd worse; spread borrowed)': the check's power and false-replicated
    rate at its seeds, or why none is stated."""
    if not ops or ops.get("power") is None:
        return "not stated" + (f" ({ops['spread_model']} spread)" if ops and ops.get("spread_model") == "none" else "")
    false = "" if ops.get("false_replicated") is None else f" / {ops['false_replicated']:.2f}"
    what = f"{ops['wrong_effect']}; " if ops.get("wrong_effect") else ""
    return f"{ops['power']:.2f}{false} ({what}spread {ops['spread_model'].replace('_', '-')})"


def checks_table(report: dict) -> Section:
    rows = []
    for row in report["checks"]:
        o = row["observed"]
        verdict = f"**{row['verdict']}**" + ("" if row["required"] else " (informational)")
        rows.append([row["id"], judged_cell(row), o.get("display") or fmt(o.get("value")), seed_cell(o),
                     operating_cell(row.get("operating")), verdict])
    table = Table(["check", "judged against", "observed", "seeds", "power / false replicated", "verdict"], rows,
                  cls="checks")
    return Section("Checks", [table] if rows else ["No check of this paper's tier applies to this sweep."], id="checks")


def _check_details(row: dict) -> str:
    e, o = row["expected"], row["observed"]
    spread = f" ± {fmt(e['spread'])}" if e.get("spread") else ""
    seeds = f", {e['seeds']} seeds" if e.get("seeds") else ""
    deriv = f"; {e['derivation']}" if e.get("derivation") else ""
    interval = f" Interval: {o['interval']}." if o.get("interval") else ""
    more = f" About {row['more_seeds_needed']} more seeds would decide it." if row.get("more_seeds_needed") else ""
    ops = row.get("operating") or {}
    if ops.get("power") is not None:
        false = (f"; a method {ops['wrong_effect']} reads replicated {ops['false_replicated']:.0%} of the time"
                 if ops.get("false_replicated") is not None else "")
        more += (f" At {ops['seeds']} seeds a method at the paper's value reads replicated "
                 f"{ops['power']:.0%} of the time{false}; spread: {ops['spread_source']}.")
    elif ops:
        more += f" Spread: {ops['spread_source']}." + (f" {ops['note'][0].upper()}{ops['note'][1:]}." if ops.get("note") else "")
    return (f"**{row['id']}** ({row['kind']}, `{row['metric']}`): **{row['verdict']}**: {row['reason'].rstrip('.')}. "
            f"Expected {fmt(e['value'])}{spread} ({e['source']}{seeds}{deriv}).{interval}{more}")


def task_sections(report: dict, charts: dict[str, str]) -> list[Section]:
    """Per task: its chart (every arm), each check's details, its Q bias, its unfinished runs."""
    by_task = defaultdict(list)
    for row in report["checks"]:
        by_task[row["task"]].append(row)
    out = []
    for task in sorted(set(by_task) | {t for t in charts if not t.endswith(".svg")}):
        blocks = []
        if task in charts:
            blocks.append(Chart(charts[task], f"{task} learning curves"))
        else:
            blocks.append("No chart: no run of this task logged an evaluation.")
        blocks.append([_check_details(r) for r in by_task.get(task, [])] or ["No check reads this task."])
        bias = [q for q in report.get("q_bias", []) if q["task"] == task]
        if bias:
            blocks.append("Normalized Q bias at the last evaluation ((Q(s,a) - discounted return) / |mean discounted "
                          "return| along one evaluation episode; negative is underestimation):")
            blocks.append(Table(["arm", "env steps", "seeds", "mean", "std"],
                                [[q["arm"], fmt(q["env_steps"]), str(q["seeds"]), f"{q['mean']:.3g}", f"{q['std']:.3g}"]
                                 for q in bias]))
        clips = [v for v in report.get("videos", []) if v["task"] == task]
        if clips:
            blocks.append("The last evaluation's first episode of each recorded run (`--video`; every evaluation's "
                          "is in the run's video/ directory):")
            blocks += [Video(v["path"], f"{v['arm']} seed {v['seed']} at {fmt(v['env_steps'])} env steps")
                       for v in clips]
        bad = [f"{r['arm']}/seed_{r['seed']}: " + r.get("state", f"{r['status']} at {r['env_steps']} env steps: "
                                                              f"{r['reason']}")
               for r in report["run_list"] if r["task"] == task and r["status"] != "ok"]
        bad += [f"{m['arm']}/seed_{m['seed']}: missing (asked for, never written)"
                for m in report.get("missing_runs", []) if m["task"] == task]
        if bad:
            blocks += ["Failed, diverged, unfinished or missing runs (counted in every check, never dropped):", bad]
        out.append(Section(task, blocks, level=3, id=f"task-{task}"))
    return [Section("Per task", [], id="tasks")] + out


def aggregate_section(report: dict, charts: dict[str, str]) -> Section:
    agg = report.get("aggregate") or {}
    if not agg:
        return Section("Across tasks", [f"No aggregate: {report.get('aggregate_note') or 'no normalized scores'}."],
                       id="aggregate")
    rows = [[arm, str(a["tasks"]), str(a["runs"]), *(f"{fmt(a[k][0], 3)} [{fmt(a[k][1], 3)}, {fmt(a[k][2], 3)}]"
                                                      for k in ("iqm", "mean", "optimality_gap"))]
            for arm, a in agg.items()]
    blocks = ["Scores normalized by the paper's value at the same budget (1 = the paper's number), from the value "
              "checks this sweep reached; 95% intervals from a stratified bootstrap over seeds within each "
              "task/budget cell (rliable). A summary: the per-task checks decide.",
              Table(["arm", "task/budget cells", "runs", "IQM", "mean", "optimality gap"], rows)]
    blocks += [Chart(charts[n], n) for n in ("aggregate_intervals.svg", "aggregate_profile.svg") if n in charts]
    return Section("Across tasks", blocks, id="aggregate")


def substitutions_section(report: dict) -> Section:
    subs = report.get("substitutions_in_sweep", report["substitutions"])
    blocks = [list(subs)] if subs else ["None concern this sweep."]
    others = len(report["substitutions"]) - len(subs)
    if others:
        blocks.append(f"({others} other substitution(s) of this paper concern only tasks not in this sweep: report.json "
                      "`substitutions` lists them all.)")
    if report.get("band_rule"):
        blocks.append(f"Tolerance bands: {report['band_rule']}.")
    return Section("Substitutions and deviations that concern this sweep", blocks, id="substitutions")


COST_COLUMNS = (("wall_s", "wall s"), ("collect_s", "collect s"), ("update_s", "update s"),
                ("updates_per_s", "updates/s"), ("parameters", "parameters"), ("peak_rss_bytes", "peak RSS MiB"))


def cost_section(report: dict) -> Section:
    costs = report.get("costs") or []
    if not costs:
        return Section("Cost", ["No run has finished, so no cost is known yet."], id="cost")
    rows, why = [], {}
    for c in costs:
        cells = [c["task"], c["arm"], str(c["seeds"])]
        for key, _ in COST_COLUMNS:
            v = c.get(key)
            if v is None:
                cells.append("not recorded")
                why[key] = c.get("not_recorded", {}).get(key, "not in these runs' done.json")
            else:
                cells.append(f"{int(v):,}" if key == "parameters" else fmt(v / 2**20 if key == "peak_rss_bytes" else v))
        rows.append(cells)
    blocks = ["Mean over finished seeds. Wall time of whole runs, split into env collection and gradient updates "
              "(evaluation is the rest); peak memory is the run process's peak RSS.",
              Table(["task", "arm", "seeds", *(h for _, h in COST_COLUMNS)], rows)]
    if why:
        blocks.append([f"{dict(COST_COLUMNS)[k]}: {v}" for k, v in why.items()])
    return Section("Cost", blocks, id="cost")


def provenance_section(report: dict) -> Section:
    return Section("Provenance", [[
        f"{report['title']}. {report['citation']}.",
        f"generated {report['generated']} at commit {report['commit']}; runs made at {', '.join(report['run_commits'])}",
        f"protocol {report['protocol_sha256']}; device {report['device']}; machine {_machine(report.get('machine'))}",
        f"budget {fmt(report['budget'])} env steps; action repeat {', '.join(map(str, report['action_repeat']))}",
        f"verdict rule: {report['verdict_rule']}",
    ]], id="provenance")


def _machine(m) -> str:
    if isinstance(m, dict):
        return ", ".join(f"{k} {v}" for k, v in m.items())
    return str(m) if m else "not recorded"


HOW_TO_READ = [
    "*Suite verdicts* (first, where the paper publishes per-seed values): per arm and budget over the tier's tasks, "
    "the mean over tasks of P(one of our seeds beats one of the paper's); replicated when its 90% interval lies "
    "inside 0.5 +- 0.15 and neither guard fires (the tasks' differences no larger than the paper's own seeds "
    "make; no task differing by Welch-Hsu with Holm), not replicated when it lies outside or a guard fires. Per "
    "task: *differs*, *equivalent within the band* (two one-sided tests), or *consistent: no difference shown*, "
    "with the smallest difference these seeds would detect at 80% power. The per-check verdicts below keep their "
    "rule, each on its own.",
    "*power / false replicated* (checks table): the chance a method at the paper's value reads replicated at this "
    "check's seeds, and the chance a stated wrong one does (one seed sd worse; 20% slower for steps; lr = 0 for a "
    "gate), simulated from the paper's seeds or its published spread, or from a borrowed spread the row names. A "
    "value or steps check reads replicated only where its power is at least 0.8; below it an interval inside the "
    "band reads inconclusive and says how many more seeds would give the check that power.",
    "*replicated*: the whole 95% interval lies inside the tolerance band (at or above an at-least threshold). "
    "Where the paper's seeds are published, the interval is for ours minus the paper's and the band becomes a "
    "margin around 0, so the paper's own uncertainty counts.",
    "*not replicated*: the whole interval lies outside the band (far above it usually means a counting bug).",
    "*inconclusive*: anything else: an interval straddling the band, too few seeds for any interval, or a seed "
    "asked for that is missing, failed or unfinished. The reason says how many more seeds would decide it if our "
    "mean and spread held.",
    "Orderings (A beats B) are decided by an exact one-sided rank test at 5% each way; with 2 against 2 seeds no "
    "ordering can be shown.",
    "Diverged seeds count at their last finite evaluation (steps: as never crossing), a best case for them, so no "
    "check is called replicated in their arm's favour while they are there.",
    "Charts: every seed thin (numbered in the legend), the mean of the seeds the checks read bold with its 95% "
    "interval band; a diamond with its band at each value check's budget, our interval beside it; a dashed red line "
    "at an at-least gate's threshold; a shaded vertical band and the paper's and our medians for steps to threshold; "
    "the official per-seed curves grey behind ours where they ship; a cross where a seed diverged.",
    "report.json has the same content for machines; report.html is this page for a browser (sortable checks "
    "table, charts inline); report.rrd opens in the rerun viewer (`rerun report.rrd`).",
]


def sections(report: dict, charts: dict[str, str]) -> list[Section]:
    return [*suite_sections(report), verdict_count(report), checks_table(report), *task_sections(report, charts),
            aggregate_section(report, charts), *variants_section(report), substitutions_section(report),
            cost_section(report),
            provenance_section(report), Section("How to read this report", [HOW_TO_READ], id="how")]


# ----------------------------------------------------------------------------- markdown
def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _md_block(block, svg_dir: str) -> list[str]:
    if isinstance(block, str):
        return [block, ""]
    if isinstance(block, Chart):
        return [f"![{block.alt}]({svg_dir}/{block.name})", ""]
    if isinstance(block, Video):
        return [f"- video: [{block.caption}]({block.path})", ""]
    if isinstance(block, Table):
        lines = ["| " + " | ".join(block.header) + " |", "|" + "---|" * len(block.header)]
        return lines + ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in block.rows] + [""]
    return [f"- {item}" for item in block] + [""]


def to_md(report: dict, charts: dict[str, str], svg_dir: str = "report_svg") -> str:
    lines = [first_line(report), ""]
    for sec in sections(report, charts):
        if sec.title:
            lines += ["#" * sec.level + " " + sec.title, ""]
        for block in sec.blocks:
            lines += _md_block(block, svg_dir)
    return "\n".join(lines).rstrip("\n") + "\n"


# ----------------------------------------------------------------------------- html
def _inline(text: str) -> str:
    """Escape, then the little markdown the blocks use: **bold**, *emphasis*, `code`."""
    t = html.escape(text, quote=False)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"(?<![\w*])\*([^*\s][^*]*?)\*(?![\w*])", r"<em>\1</em>", t)


def _html_block(block, svgs: dict[str, str], videos: dict[str, bytes] | None = None) -> str:
    if isinstance(block, Video):
        data = (videos or {}).get(block.path)
        cap = html.escape(block.caption)
        link = f'<a href="{html.escape(block.path)}">{html.escape(block.path)}</a>'
        if data is None:
            return f'<figure class="video"><figcaption>{cap}: {link} (linked, not inline)</figcaption></figure>'
        src = "data:video/mp4;base64," + base64.b64encode(data).decode()
        return (f'<figure class="video"><video controls muted loop playsinline preload="metadata" src="{src}">'
                f'</video><figcaption>{cap} ({link})</figcaption></figure>')
    if isinstance(block, str):
        return f"<p>{_inline(block)}</p>"
    if isinstance(block, Chart):
        doc = svgs.get(block.name, "")
        doc = re.sub(r"^<\?xml[^>]*>\s*", "", doc)
        return f'<figure class="chart" data-chart="{html.escape(block.name)}">{doc}</figure>'
    if isinstance(block, Table):
        cls = f' class="{block.cls}"' if block.cls else ""
        head = "".join(f'<th data-col="{i}">{html.escape(h)}</th>' for i, h in enumerate(block.header))
        body = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in block.rows)
        return f"<table{cls}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    return "<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in block) + "</ul>"


STYLE = """body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:.5em 0;font-size:13px}th,td{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:top}
table.checks th{cursor:pointer;background:#f3f3f3;user-select:none}table.checks th.sorted-asc::after{content:" \\25B2"}
table.checks th.sorted-desc::after{content:" \\25BC"}figure.chart{margin:.5em 0}figure.chart svg{display:block;width:100%;max-width:960px;height:auto}code{background:#f4f4f4;padding:0 2px}
figure.video{display:inline-block;margin:.5em 1em .5em 0;vertical-align:top}figure.video video{display:block;width:256px;height:auto;image-rendering:pixelated;background:#000}
figure.video figcaption{font-size:13px}"""

SCRIPT = r"""(function(){
  var table = document.querySelector('table.checks');
  if (!table) return;
  var body = table.tBodies[0];
  function key(cell){ var t = cell.textContent.trim(); var n = parseFloat(t.replace(/^>/, ''));
    return isNaN(n) ? t.toLowerCase() : n; }
  Array.prototype.forEach.call(table.tHead.rows[0].cells, function(th, col){
    th.addEventListener('click', function(){
      var asc = !th.classList.contains('sorted-asc');
      Array.prototype.forEach.call(table.tHead.rows[0].cells, function(h){ h.classList.remove('sorted-asc', 'sorted-desc'); });
      th.classList.add(asc ? 'sorted-asc' : 'sorted-desc');
      var rows = Array.prototype.slice.call(body.rows);
      rows.sort(function(a, b){ var x = key(a.cells[col]), y = key(b.cells[col]);
        if (typeof x !== typeof y) { x = String(x); y = String(y); }
        return (x < y ? -1 : x > y ? 1 : 0) * (asc ? 1 : -1); });
      rows.forEach(function(r){ body.appendChild(r); });
    });
  });
  var m = /^#sort-(\d+)(-desc)?$/.exec(location.hash);  // a link can name a sorted view: #sort-4-desc
  if (m && table.tHead.rows[0].cells[+m[1]]) {
    var th = table.tHead.rows[0].cells[+m[1]];
    th.click();
    if (m[2]) th.click();
  }
  document.body.setAttribute('data-ready', String(body.rows.length));
})();"""


def to_html(report: dict, charts: dict[str, str], svgs: dict[str, str], videos: dict[str, bytes] | None = None) -> str:
    """One self-contained page: SVG inline, the checks table sortable by clicking its header,
    no network (no external script, style, font or image); ``videos`` (path -> MP4 bytes) are
    embedded, within the bounds above, and any other recorded video linked by its relative path."""
    title = first_line(report)[2:]
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>", f"<h1>{html.escape(title)}</h1>"]
    for sec in sections(report, charts):
        attr = f' id="{html.escape(sec.id)}"' if sec.id else ""
        parts.append(f"<section{attr}>")
        if sec.title:
            parts.append(f"<h{sec.level}>{html.escape(sec.title)}</h{sec.level}>")
        parts += [_html_block(b, svgs, videos) for b in sec.blocks]
        parts.append("</section>")
    parts += [f"<script>{SCRIPT}</script>", "</body></html>"]
    return "\n".join(parts) + "\n"
