"""The batched environment: episode loop, recording, forward reinterpretation, multi-subtask switching."""

from __future__ import annotations

import numpy as np
import torch
from agent_world import ConstantFeatures, corridor_graph

from vnla_tools.agent.config import load_config
from vnla_tools.agent.env import EnvSettings, EpisodeBatch
from vnla_tools.agent.rollout import Rollout, RolloutMode
from vnla_tools.agent.tasks import AgentTask
from vnla_tools.agent.vocab import build_vocab
from vnla_tools.nav.actions import END, FIRST_GOAL, FORWARD, IGNORE, LEFT, RIGHT, forward_actions
from vnla_tools.nav.sim import BatchSimulator


def make_batch(goal_sets_list, starts, budgets, settings=None, heading=0.0):
    graph = corridor_graph()
    sim = BatchSimulator({"corridor": graph})
    tasks = [
        AgentTask(f"{i}_0", "corridor", start, heading, "find it .", goal_sets, (5,), ("a", "b"), "asknav")
        for i, (goal_sets, start) in enumerate(zip(goal_sets_list, starts))
    ]
    return EpisodeBatch(
        sim, ConstantFeatures(), tasks, np.array(budgets), settings or EnvSettings(), np.random.default_rng(0)
    )


def test_teacher_targets_and_recording_until_end():
    batch = make_batch([(("v3",),), (("v1",),)], ["v1", "v1"], [10, 10])
    assert batch.nav_targets().tolist() == [FORWARD, END]
    batch.step(np.array([FORWARD, END]))
    assert batch.ended.tolist() == [False, True]
    assert batch.trajectory == [[1, 2], [1, 1]] and batch.actions == [[FORWARD], [END]]
    # an ended agent still steps, but nothing is recorded; its stop target becomes <ignore>
    batch.step(np.array([FORWARD, LEFT]))
    assert batch.trajectory[1] == [1, 1] and batch.trajectory[0] == [1, 2, 3]
    assert batch.nav_targets().tolist()[0] == END
    assert batch.nav_targets()[1] in (RIGHT, LEFT, IGNORE)


def test_time_budget_ends_episode():
    batch = make_batch([(("v7",),)], ["v0"], [2])
    batch.step(np.array([FORWARD]))
    assert not batch.ended[0]
    batch.step(np.array([FORWARD]))
    assert batch.ended[0] and batch.done and len(batch.actions[0]) == 2


def test_forward_reinterpretation_follows_the_goal_path():
    batch = make_batch([(("v0",),)], ["v3"], [5], heading=np.pi)
    assert forward_actions(batch.sim, batch.current_goals())[:, 0].tolist() == [1]
    batch.step(np.array([FORWARD]))
    assert batch.sim.viewpoint_ix.tolist() == [2]
    # facing +y while the goal is behind: forward takes the candidate closest to the view centre
    batch = make_batch([(("v0",),)], ["v3"], [5], heading=0.0)
    batch.step(np.array([FORWARD]))
    assert batch.sim.viewpoint_ix.tolist() == [4]


def test_unmoved_counter_and_deviation():
    batch = make_batch([(("v7",),)], ["v3"], [20])
    for _ in range(3):
        batch.step(np.array([LEFT]))
    assert batch.unmoved_run.tolist() == [4]
    assert batch.deviation().tolist() == [0.0]
    batch.step(np.array([RIGHT]))
    assert batch.unmoved_run.tolist() == [5]


def test_three_subtasks_switch_in_order_with_marker():
    batch = make_batch([(("v2",), ("v4",), ("v5",))], ["v1"], [20])
    assert batch.nav_targets().tolist() == [FORWARD]
    batch.step(np.array([FORWARD]))
    assert batch.subtask.tolist() == [1] and batch.switched.tolist() == [True]
    assert batch.nav_targets().tolist() == [FIRST_GOAL]
    batch.step(np.array([FIRST_GOAL]))  # no-op step, the subtask does not change again
    assert batch.subtask.tolist() == [1] and batch.nav_targets().tolist() == [FORWARD]
    batch.step(np.array([FORWARD]))
    batch.step(np.array([FORWARD]))
    assert batch.subtask.tolist() == [2]
    compat = make_batch([(("v2",), ("v4",))], ["v1"], [20], EnvSettings(first_goal="compat"))
    compat.step(np.array([FORWARD]))
    assert compat.subtask.tolist() == [1] and compat.nav_targets().tolist() == [FORWARD]


def test_teacher_policy_rollout_reaches_every_goal_and_asks_within_budget():
    config = load_config("verbal_hard")
    starts = ["v0", "v7", "v3", "v5"]
    goals = [(("v6",),), (("v1", "v2"),), (("v7",),), (("v0",),)]
    rollout = Rollout(None, build_vocab(["find it ."]), config)
    batch = make_batch(goals, starts, [25] * 4)
    rollout(batch, RolloutMode("teacher", "teacher"), torch.Generator(), np.random.default_rng(0))
    finals = [t[-1] for t in batch.trajectory]
    assert finals == [6, 2, 7, 0]
    assert all(a[-1] == END for a in batch.actions)
    assert all(len(s) <= b for s, b in zip(batch.ask_steps, batch.ask_budget))
    batch = make_batch(goals, starts, [25] * 4)
    rollout(batch, RolloutMode("random-walk", "first"), torch.Generator(), np.random.default_rng(0))
    assert [len(s) for s in batch.ask_steps] == batch.ask_budget.tolist()
    assert all(len(a) == 25 and END not in a for a in batch.actions)


def implicit_batch(goal_sets, start, task_type="implicit"):
    graph = corridor_graph()
    task = AgentTask("1", "corridor", start, 0.0, "find it .", goal_sets, (5,), ("a",), task_type)
    return EpisodeBatch(
        BatchSimulator({"corridor": graph}),
        ConstantFeatures(),
        [task],
        np.array([30]),
        EnvSettings(),
        np.random.default_rng(0),
    )


def test_implicit_three_subtasks_switch_in_any_order_and_replan():
    # stored plan v0, v6, v4; the agent steps from v3 onto v4 first
    batch = implicit_batch((("v0",), ("v6",), ("v4",)), "v3")
    assert batch.current_goals()[0, 0] == 0
    batch.step(np.array([FORWARD]))
    assert batch.subtask.tolist() == [1] and batch.switched.tolist() == [True]
    # v4 reached; from there v6 then v0 (2 + 6 edges) beats v0 then v6 (4 + 6)
    assert batch.goals[0, :, 0].tolist() == [4, 6, 0]
    assert batch.path_nodes[0, 1, 0, :3].tolist() == [3, 4, 5]  # start paths move with their goals
    assert batch.nav_targets().tolist() == [FIRST_GOAL]
    batch.step(np.array([FIRST_GOAL]))
    batch.step(np.array([FORWARD]))
    batch.step(np.array([FORWARD]))
    assert batch.subtask.tolist() == [2] and batch.current_goals()[0, 0] == 0
    # standing on a reached goal again changes nothing
    batch.step(np.array([FIRST_GOAL]))
    assert batch.subtask.tolist() == [2]


def test_out_of_order_arrival_keeps_the_plan_on_a_tie():
    batch = implicit_batch((("v1",), ("v7",), ("v4",)), "v3")
    batch.step(np.array([FORWARD]))
    assert batch.goals[0, :, 0].tolist() == [4, 7, 1]  # v7 then v1 ties v1 then v7 (9 edges): the plan's order


def test_explicit_and_two_subtask_implicit_tasks_keep_their_order():
    for goal_sets, task_type in (
        ((("v0",), ("v6",), ("v4",)), "explicit"),
        ((("v0",), ("v4",)), "implicit"),
    ):
        batch = implicit_batch(goal_sets, "v3", task_type)
        batch.step(np.array([FORWARD]))
        assert batch.subtask.tolist() == [0] and batch.goals[0, :, 0].tolist() == [int(g[0][1]) for g in goal_sets]
