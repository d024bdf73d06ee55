"""Plain SAC on Pendulum-v1: the throwaway seventh paper of tests/test_seventh_paper.py, added from
this folder alone (REPLICATE_PAPERS_PATH) with REDQ's parts: its gymnasium env, its SACConfig from
the agent table, its agent and its replay. Which SAC it is, the protocol file says."""

from __future__ import annotations

from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from replications import redq

PAPER = Paper("sac_pendulum", OffPolicyTrainer, redq.agent_config, make_env=redq.make_env,
              make_agent=redq.make_agent, replay=redq.replay_config, network_bytes=redq.network_bytes,
              learning_disabled={"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}},
              settings_configs=redq.settings_configs)
