"""The update benches' machinery (issue 31): the ISA a child process really ran, FLOP counts that
match the layers' arithmetic, the roofline's limits, and the official updates' loader."""

import json
import sys
import textwrap

import pytest
import torch
import torch.nn.functional as F

from benchmarks import isa, official, roofline


def measure(progress=None, value: int = 0) -> dict:
    """A child's measurement (this module stands in for a bench): what it was asked and its ISA."""
    progress("toy", {"value": value})
    return {"value": value, "capability": torch.backends.cpu.get_cpu_capability()}


def test_a_capped_child_reports_the_isa_that_ran(monkeypatch):
    monkeypatch.setattr(isa, "CAPS", {"native": {}, "default": {"ATEN_CPU_CAPABILITY": "default",
                                                                 "ONEDNN_MAX_CPU_ISA": "SSE41"}})
    seen = []
    out = isa.measure_each(__name__, {"value": 3}, ("tuned", "glibc"), lambda v, f: seen.append(v))
    capped = out["default"]["glibc"]
    assert capped["value"] == 3 and capped["capability"] == "DEFAULT" and capped["allocator"] == "glibc"
    assert capped["kernels"] == {"aten": "DEFAULT", "onednn": "Intel SSE4.1"}
    assert out["native"]["tuned"]["kernels"]["aten"] == torch.backends.cpu.get_cpu_capability()
    assert seen == ["native tuned", "native glibc", "default tuned", "default glibc"]


def test_the_avx2_cap_is_skipped_only_where_the_machine_is_avx2():
    out = isa.measure_each(__name__, {}, ("tuned",))
    native_avx2 = out["native"]["tuned"]["kernels"]["aten"] == "AVX2"
    assert ("same_as" in out["avx2"]) == native_avx2
    if not native_avx2:
        assert out["avx2"]["tuned"]["kernels"]["aten"] == "AVX2"


def test_summary_sets_ours_against_the_official_update_per_allocator():
    results = {"native": {"tuned": {"kernels": {"aten": "AVX512"}, "best_fp32_variant": "fp32",
                                    "fp32_s_per_update_min": 0.5, "official_s_per_update_min": 1.0},
                          "glibc": {"fp32_s_per_update_min": 0.8, "official_s_per_update_min": 1.5}},
               "avx2": {"tuned": {"kernels": {"aten": "AVX2"}, "best_fp32_variant": "fp32_1thread",
                                  "fp32_s_per_update_min": 0.6}}}
    s = isa.summary(results, "fp32")
    assert s["native"]["speedup_same_allocator"] == 2.0 and s["native"]["speedup_vs_official_as_run"] == 3.0
    assert "speedup_same_allocator" not in s["avx2"]
    assert s["best_differs_by_isa"] is True
    assert "kernel_picks_differ_by_isa" not in s  # no child measured picks


def test_the_paired_speed_up_takes_each_round_as_one_load():
    # ours had one quiet round the official never got: the ratio of the minima credits it, round by round not
    official_rounds, ours_rounds = [1.0, 2.0, 2.0], [0.5, 2.0, 2.2]
    paired = isa.paired_ratio(official_rounds, ours_rounds)
    assert paired == {"rounds": [2.0, 1.0, 0.909], "median": 1.0}
    results = {"native": {"tuned": {"kernels": {"aten": "AVX2"}, "fp32_s_per_update_min": min(ours_rounds),
                                    "official_s_per_update_min": min(official_rounds),
                                    "official_over_fp32_rounds": paired}}}
    s = isa.summary(results, "fp32")["native"]
    assert s["speedup_same_allocator"] == 2.0 and s["speedup_same_allocator_paired"]["median"] == 1.0


def test_summary_says_whether_the_kernel_picks_differ_by_isa():
    def child(aten, shift):
        return {"tuned": {"kernels": {"aten": aten}, "fp32_s_per_update_min": 0.5,
                          "kernel_picks": {"adam": {"option": "foreach", "ms": {}, "refused": []},
                                           "shift": {"option": shift, "ms": {}, "refused": []}}}}
    same = isa.summary({"native": child("AVX512", "slice-copy"), "avx2": child("AVX2", "slice-copy")}, "fp32")
    assert same["native"]["kernel_picks"] == {"adam": "foreach", "shift": "slice-copy"}
    assert same["kernel_picks_differ_by_isa"] is False
    assert isa.summary({"native": child("AVX512", "gather"), "avx2": child("AVX2", "slice-copy")},
                       "fp32")["kernel_picks_differ_by_isa"] is True


def test_flop_counts_are_the_layers_arithmetic():
    x = torch.randn(2, 3, 9, 9, requires_grad=True)
    w = torch.randn(4, 3, 3, 3, requires_grad=True)
    lin = torch.nn.Linear(4 * 7 * 7, 5)
    flops = roofline.count_flops(lambda: lin(F.conv2d(x, w).flatten(1)).sum().backward())
    conv = 2 * 2 * 4 * 7 * 7 * 3 * 9  # 2 * outputs * (in * kernel) multiply-adds
    assert flops["conv_gflop"] * 1e9 == pytest.approx(3 * conv)  # forward, data and weight gradients
    mm = 2 * 2 * 196 * 5
    assert flops["matmul_gflop"] * 1e9 == pytest.approx(3 * mm)


def test_limits_follow_the_rates():
    flops = {"gflop": 12.0, "conv_gflop": 10.0, "matmul_gflop": 2.0}
    conv = [{"layer": 1, "pass": "forward", "ms": 50.0, "gflop_per_s": 100.0},
            {"layer": 1, "pass": "weight_grad", "ms": 100.0, "gflop_per_s": 50.0}]
    gemm = [{"gflop_per_s": 40.0}, {"gflop_per_s": 80.0}]  # the update's own shape, then the square peak
    out = roofline.limit(flops, conv, gemm, measured_s=0.5, conv_uses=lambda r: 2 if r["pass"] == "forward" else 1)
    assert out["limit_s"] == pytest.approx(10 / 100 + 2 / 80)
    assert out["kernel_floor_s"] == pytest.approx(2 * 0.05 + 0.1 + 2 / 40)
    assert out["over_limit"] == pytest.approx(0.5 / 0.125, rel=1e-2) and out["achieved_gflop_per_s"] == 24.0


def test_the_official_drqv2_loads_unchanged_with_stand_ins_for_what_it_never_calls(tmp_path, monkeypatch):
    (tmp_path / "drqv2.py").write_text(textwrap.dedent('''
        import hydra
        import utils
        class DrQV2Agent:
            def __init__(self, **kw):
                self.kw = kw
    '''))
    (tmp_path / "utils.py").write_text("from omegaconf import OmegaConf\n")
    for name in ("drqv2", "utils", "hydra", "omegaconf"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.setenv(official.DRQV2_ENV, str(tmp_path))
    agent = official.drqv2_agent(official.where(official.DRQV2_ENV))
    assert agent.kw["obs_shape"] == (9, 84, 84) and agent.kw["lr"] == 1e-4 and agent.kw["hidden_dim"] == 1024
    monkeypatch.setenv(official.DRQV2_ENV, str(tmp_path / "nosuch"))
    assert official.where(official.DRQV2_ENV) is None
    assert "holds no drqv2.py" in official.missing(official.DRQV2_ENV, "facebookresearch/drqv2")["official"]
    monkeypatch.delenv(official.DRQV2_ENV)
    assert official.where(official.DRQV2_ENV) is None
    assert "DRQV2_OFFICIAL" in json.dumps(official.missing(official.DRQV2_ENV, "facebookresearch/drqv2"))


def test_the_redq_benchs_headline_leaves_out_an_official_update_that_did_not_run():
    from benchmarks import official, redq_update

    hopper = {"redq": {"s_per_update_min": 0.015}, "best_fp32_variant": "redq",
              **official.missing(official.REDQ_ENV, "watchernyu/REDQ")}
    assert redq_update.headline(hopper) == {"best_fp32_variant": "redq", "redq_s_per_update_min": 0.015}
    hopper.update(official={"s_per_update_min": 0.025}, official_over_redq_rounds={"rounds": [1.6], "median": 1.6})
    assert redq_update.headline(hopper)["official_s_per_update_min"] == 0.025
    assert redq_update.headline(hopper)["official_over_redq_rounds"]["median"] == 1.6


def test_limits_by_round_set_each_round_against_its_own_rates():
    flops = {"gflop": 2.0, "conv_gflop": 0.0, "matmul_gflop": 2.0}
    quiet = ([], [{"gflop_per_s": 100.0}, {"gflop_per_s": 200.0}])  # own shape, then the square peak
    busy = ([], [{"gflop_per_s": 50.0}, {"gflop_per_s": 100.0}])  # the same kernels at half speed
    out = roofline.by_round(flops, [quiet, busy], measured_s=[0.02, 0.04], official_s=[0.05, 0.08])
    assert out["limit_s"] == [0.01, 0.02] and out["kernel_floor_s"] == [0.02, 0.04]
    # the busy round is slower, and so are its bounds: each round reads the same
    assert out["over_limit"] == {"rounds": [2.0, 2.0], "median": 2.0}
    assert out["over_kernel_floor"] == {"rounds": [1.0, 1.0], "median": 1.0}
    assert out["official_over_limit"]["rounds"] == [5.0, 4.0]
    assert out["official_over_kernel_floor"] == {"rounds": [2.5, 2.0], "median": 2.25}
    # one bound timed in the quiet round for both would have read the busy round as 2x further off
    once = [roofline.limit(flops, *quiet, measured_s=m)["over_kernel_floor"] for m in (0.02, 0.04)]
    assert once == [1.0, 2.0]
    assert "official_over_limit" not in roofline.by_round(flops, [quiet], measured_s=[0.02])


def test_the_eager_limit_adds_the_op_sequences_fixed_cost():
    flops = {"gflop": 2.0, "conv_gflop": 0.0, "matmul_gflop": 2.0}
    rates = [([], [{"gflop_per_s": 100.0}, {"gflop_per_s": 200.0}])] * 2
    out = roofline.by_round(flops, rates, measured_s=[0.02, 0.03], official_s=[0.06, 0.06], fixed_s=[0.002, 0.005])
    assert out["eager_limit_s"] == [0.012, 0.015]  # the peak limit, 10 ms, plus each round's fixed cost
    assert out["over_eager_limit"]["rounds"] == [round(0.02 / 0.012, 3), 2.0]
    assert out["official_over_eager_limit"]["rounds"] == [5.0, 4.0]
    once = roofline.limit(flops, *rates[0], measured_s=0.02, fixed_s=0.002)
    assert (once["eager_limit_s"], once["over_eager_limit"]) == (0.012, 1.67)
    assert "eager_limit_s" not in roofline.by_round(flops, rates, measured_s=[0.02, 0.03])
    assert "eager_limit_s" not in roofline.limit(flops, *rates[0], measured_s=0.02)


def test_the_near_empty_update_runs_ours_op_sequence_and_another_pick_does_not():
    from agents.sac import SACAgent
    from benchmarks import redq_update

    replay = redq_update.filled_replay(11, 3, n=600)
    ours = SACAgent(11, 3, redq_update.CONFIGS["redq"], seed=0)
    ours.use_kernels({"critic_head": "product"})
    count = lambda agent: roofline.op_count(lambda: agent.update(replay, 0))  # noqa: E731
    ours_ops = count(ours)
    assert ours_ops > 20 * 100  # every op of G=20 gradient updates, each over a hundred
    assert count(redq_update.near_empty(11, 3, {"critic_head": "product"})) == ours_ops
    # the head's other backward is another sequence: the check that guards the eager limit can fail
    assert count(redq_update.near_empty(11, 3, {"critic_head": "bmm"})) != ours_ops
