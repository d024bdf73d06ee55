"""Protocols: validation names file and key; expected numbers stay in step with the curves."""

from pathlib import Path

import pytest

import protocols
from protocols import ProtocolError, derive


def test_every_protocol_loads_and_every_expected_number_has_a_source():
    from replications import PAPERS

    files = sorted(p.stem for p in protocols.PROTOCOL_DIR.glob("*.toml") if not p.stem.endswith("_expected"))
    assert files == sorted(PAPERS)  # every protocol file is a paper's, every paper has one
    for name in files:
        p = PAPERS[name].protocol()
        assert p.tiers and p.arms and p.tasks
        for c in p.checks:
            assert c.expected.source.strip(), c.id
            for tier in c.tiers:
                assert tier in protocols.TIERS


def test_drqv2_expected_file_is_what_the_curves_give():
    path = Path(protocols.PROTOCOL_DIR) / "drqv2_expected.toml"
    assert path.read_text() == derive.render("drqv2"), "rerun: python -m protocols.derive drqv2"


def test_drqv2_numbers_match_the_published_summary():
    # docs/references/drqv2.md#official-curves, derived from the same curves:
    # cartpole_swingup 626±254 at 100k, 846±17 at 500k
    p = protocols.load_paper("drqv2")
    by_id = {c.id: c for c in p.checks}
    c = by_id["drqv2/cartpole_swingup/return@100k"]
    assert round(c.expected.value) == 626 and round(c.expected.spread) == 254
    assert round(by_id["drqv2/cartpole_swingup/return@500k"].expected.value) == 846
    assert by_id["drqv2/walker_walk/return@1M"].statistic == "median"


def test_per_task_overrides_resolve_as_the_official_configs():
    p = protocols.load_paper("drqv2")
    w = p.resolve("paper", "drqv2", "walker_walk")
    assert w.agent["batch_size"] == 512 and w.run["n_step"] == 1
    h = p.resolve("paper", "drqv2", "humanoid_run")
    assert h.agent["lr"] == 8e-5 and h.agent["feature_dim"] == 100
    assert h.agent["stddev_schedule"] == "linear(1.0,0.1,2000000)" and p.budget("paper", "humanoid_run") == 30_100_000
    assert p.resolve("paper", "drqv2", "quadruped_run").run["replay_size"] == 100_000
    assert p.resolve("paper", "fixed-noise", "cartpole_swingup").agent["stddev_schedule"] == "0.2"


BROKEN = [
    ('[paper]\nname = "x"', r"x.toml: \S+: missing"),
    ("not toml [[", "x.toml: not valid TOML"),
]


@pytest.mark.parametrize("edit,message", [
    (lambda s: s.replace('preset = "easy"', 'preset = "eazy"', 1), "tasks.cartpole_balance.preset: unknown preset 'eazy'"),
    (lambda s: s.replace('seeds = 10', 'seeds = "9-3"', 1), "tiers.paper.seeds: seed range '9-3' is empty"),
    (lambda s: s.replace('budget = 500_000', 'budget = -5', 1), "tiers.nightly.budget: must be positive"),
    (lambda s: s.replace('arms = ["drqv2"]', 'arms = ["nope"]', 1), "tiers.paper.arms: unknown arm 'nope'"),
])
def test_broken_protocol_files_name_file_and_key(tmp_path, edit, message):
    src = (Path(protocols.PROTOCOL_DIR) / "drqv2.toml").read_text()
    path = tmp_path / "drqv2.toml"
    path.write_text(edit(src))
    with pytest.raises(ProtocolError) as e:
        protocols.load(path)
    assert str(e.value).startswith("drqv2.toml: ") and message in str(e.value)
    assert "\n" not in str(e.value)


def test_a_check_without_a_source_is_refused(tmp_path):
    src = (Path(protocols.PROTOCOL_DIR) / "drqv2.toml").read_text()
    src += ('\n[[checks]]\nid = "c"\narm = "drqv2"\ntask = "cartpole_balance"\nmetric = "return@100000"\n'
            'budget = 100000\nexpected = { value = 1.0, source = " " }\nband = [0, 2]\ntiers = ["ci"]\n')
    path = tmp_path / "drqv2.toml"
    path.write_text(src)
    with pytest.raises(ProtocolError, match=r"checks\[c\]\.expected\.source: every expected number needs a source"):
        protocols.load(path)


@pytest.mark.parametrize("text,message", BROKEN)
def test_minimal_broken_files(tmp_path, text, message):
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(ProtocolError, match=message):
        protocols.load(path)


@pytest.mark.parametrize("metric, message", [
    ("return@80000..abc", "expected NAME@FRAMES or NAME@FIRST..LAST"),
    ("return@120000", "reads outside 0..budget (100000)"),
    ("return@100000..80000", "ends before it starts"),
])
def test_a_metric_outside_its_budget_or_malformed_is_refused(tmp_path, metric, message):
    src = (Path(protocols.PROTOCOL_DIR) / "drqv2.toml").read_text()
    src += (f'\n[[checks]]\nid = "c"\nkind = "at_least"\narm = "drqv2"\ntask = "cartpole_balance"\nmetric = "{metric}"\n'
            'budget = 100000\nthreshold = 1.0\nexpected = { value = 1.0, source = "x" }\ntiers = ["ci"]\n')
    path = tmp_path / "drqv2.toml"
    path.write_text(src)
    with pytest.raises(ProtocolError, match=r"checks\[c\]\.metric: ") as e:
        protocols.load(path)
    assert message in str(e.value)


def test_metric_frames_are_written_as_budgets_are():
    assert protocols.metric_span("return@300k") == (None, 300_000)
    assert protocols.metric_span("return@80k..100_000") == (80_000, 100_000)
    assert protocols.metric_span("return@0..1M") == (0, 1_000_000)


@pytest.mark.parametrize("edit,message", [
    (lambda s: s.replace('task = "pixel_reach"', 'task = "cartpole_swingup"', 1),
     "synthetic_gate.task: unknown synthetic task 'cartpole_swingup'"),
    (lambda s: s.replace("seeds = 4\nbudget = 1500", "seeds = 1\nbudget = 1500", 1),
     "synthetic_gate.seeds: 1 seed(s), fewer than min_seeds = 2"),
    (lambda s: s.replace("budget = 1500\nthreshold = 15.0", "budget = 0\nthreshold = 15.0", 1),
     "synthetic_gate.budget: must be positive"),
    (lambda s: s.replace("run = { seed_frames = 500, eval_every_frames = 500", "run = { seed_frame = 500, eval_every_frames = 500", 1),
     "synthetic_gate.run.seed_frame: unknown run setting"),
])
def test_a_broken_synthetic_gate_names_its_key(tmp_path, edit, message):
    src = (Path(protocols.PROTOCOL_DIR) / "drq.toml").read_text()
    assert "[synthetic_gate]" in src
    path = tmp_path / "drq.toml"
    path.write_text(edit(src))
    with pytest.raises(ProtocolError) as e:
        protocols.load(path)
    assert str(e.value).startswith("drq.toml: ") and message in str(e.value)


def test_the_synthetic_gate_resolves_after_the_ci_tier():
    p = protocols.load_paper("rad")
    s = p.resolve_gate()
    assert s.env["action_repeat"] == 1 and s.env["render_size"] == 38  # its own, then the ci tier's crop
    assert s.agent["hidden_dim"] == 128 and s.agent["batch_size"] == 32 and s.agent["augmentations"] == ["crop"]
    assert p.synthetic_gate.check("rad").metric == "return@1500"


def test_paper_fields_nothing_reads_are_refused(tmp_path):
    """[paper] trainer, agent and env were required and never read (issue 29): a protocol that
    still sets one is told so, in one line, rather than trusted to mean something."""
    import protocols

    text = protocols.load_paper("redq").path.read_text().replace('[paper]\n', '[paper]\nagent = "sac"\n', 1)
    (tmp_path / "redq.toml").write_text(text)
    with pytest.raises(protocols.ProtocolError, match=r"paper\.agent: no longer read"):
        protocols.load(tmp_path / "redq.toml")
