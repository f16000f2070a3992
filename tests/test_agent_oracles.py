"""Asking-teacher rules at their thresholds, budgets, advisor phrasing and look-ahead."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agent_world import ConstantFeatures, corridor_graph

from vnla_tools.agent.advisor import advise, sim_to_agent
from vnla_tools.agent.ask_teacher import REASONS, ask_teacher, entropy_gap
from vnla_tools.agent.env import EnvSettings, EpisodeBatch
from vnla_tools.agent.tasks import AgentTask, eval_time_budget, eval_time_budget_table, help_budgets, train_time_budget
from vnla_tools.agent.verbalize import verbal_easy, verbal_hard
from vnla_tools.nav.actions import ASK, ASK_IGNORE, DONT_ASK, DOWN, END, FIRST_GOAL, FORWARD, IGNORE, LEFT, RIGHT, UP
from vnla_tools.nav.sim import BatchSimulator

K = 6
PEAKED = np.eye(K)[[0]]  # certain, argmax = left


def reason_of(**overrides):
    args = dict(
        queries_unused=np.array([2]),
        at_goal=np.array([False]),
        nav_dist=PEAKED,
        forward_class=FORWARD,
        deviation=np.array([0.0]),
        unmoved_run=np.array([1]),
        traj_len=np.array([20]),
        time_step=0,
        ended=np.array([False]),
    )
    args.update(overrides)
    target, reason = ask_teacher(**args)
    return int(target[0]), REASONS[int(reason[0])]


def test_pass_when_no_rule_fires():
    assert reason_of() == (DONT_ASK, "pass")


def test_rule_0_exceed_wins_over_everything():
    assert reason_of(queries_unused=np.array([0]), deviation=np.array([99.0])) == (DONT_ASK, "exceed")
    assert reason_of(queries_unused=np.array([1]), deviation=np.array([99.0]))[1] == "deviate"


def test_rule_e_arrive_needs_forward_argmax():
    assert reason_of(at_goal=np.array([True]), nav_dist=np.eye(K)[[FORWARD]]) == (ASK, "arrive")
    assert reason_of(at_goal=np.array([True]), nav_dist=np.eye(K)[[END]]) == (DONT_ASK, "pass")


def test_rule_a_deviate_threshold_is_strict():
    assert reason_of(deviation=np.array([8.0])) == (DONT_ASK, "pass")
    assert reason_of(deviation=np.array([np.nextafter(8.0, 9.0)])) == (ASK, "deviate")


def test_rule_b_uncertain_threshold():
    # p = (x, (1-x)/5, ...): the gap grows from 0 (x = 1/6) to ln 6 (x = 1); bisect for a given gap
    def dist_with_gap(gap):
        def dist(x):
            return np.array([[x] + [(1 - x) / 5] * 5])

        lo, hi = 1 / 6, 1.0
        for _ in range(200):
            x = (lo + hi) / 2
            lo, hi = (lo, x) if entropy_gap(dist(x))[0] > gap else (x, hi)
        return dist(x)

    at = dist_with_gap(1.0 - 1e-9 + 1e-7)
    below = dist_with_gap(1.0 - 1e-6)
    assert reason_of(nav_dist=at)[1] == "pass"
    assert reason_of(nav_dist=below) == (ASK, "uncertain")
    uniform = np.full((1, K), 1 / K)
    assert entropy_gap(uniform)[0] == pytest.approx(0.0)
    assert entropy_gap(PEAKED)[0] == pytest.approx(math.log(K))


def test_rule_c_unmoved_at_nine():
    assert reason_of(unmoved_run=np.array([8])) == (DONT_ASK, "pass")
    assert reason_of(unmoved_run=np.array([9])) == (ASK, "unmoved")


def test_rule_d_why_not_at_remaining_steps():
    # queries_unused >= traj_len - time_step
    assert reason_of(queries_unused=np.array([3]), traj_len=np.array([10]), time_step=6) == (DONT_ASK, "pass")
    assert reason_of(queries_unused=np.array([3]), traj_len=np.array([10]), time_step=7) == (ASK, "why_not")


def test_rule_order_and_ablations_and_ended():
    both = dict(deviation=np.array([9.0]), unmoved_run=np.array([9]))
    assert reason_of(**both)[1] == "deviate"
    target, reason = ask_teacher(
        np.array([2]),
        np.array([False]),
        PEAKED,
        FORWARD,
        np.array([9.0]),
        np.array([9]),
        np.array([20]),
        0,
        np.array([False]),
        rules="rule_b_d",
    )
    assert REASONS[reason[0]] == "unmoved"
    target, _ = ask_teacher(
        np.array([2]),
        np.array([False]),
        PEAKED,
        FORWARD,
        np.array([0.0]),
        np.array([9]),
        np.array([20]),
        0,
        np.array([False]),
        rules="rule_a_e",
    )
    assert target[0] == DONT_ASK
    assert reason_of(ended=np.array([True]), deviation=np.array([9.0]))[0] == ASK_IGNORE


def test_help_budget_formula_and_stochastic_rounding():
    rng = np.random.default_rng(0)
    # 0.4 * 25 / 4 = 2.5 -> 2 or 3, mean 2.5
    draws = help_budgets(np.full(4000, 25), 0.4, 4, rng, 20)
    assert set(np.unique(draws)) == {2, 3}
    assert abs(draws.mean() - 2.5) < 0.05
    # integral q: exactly q, but a uniform is still drawn for every episode
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    assert help_budgets(np.array([60, 10]), 0.4, 4, rng_a, 20).tolist() == [6, 1]
    rng_b.random(2)
    assert rng_a.random() == rng_b.random()
    with pytest.raises(Exception):
        help_budgets(np.array([200]), 0.4, 4, np.random.default_rng(0), 20)


def _task(lengths, key=("bedroom", "kitchen"), goals=("v5",)):
    return AgentTask("1_0", "corridor", "v0", 0.0, "find it .", (tuple(goals),), tuple(lengths), key, "asknav")


def test_time_budgets():
    assert train_time_budget(_task([10, 13]), 25) == 12  # round(11.5) half to even
    assert train_time_budget(_task([30]), 25) == 25
    train = [_task([10, 12]), _task([14])]
    table = eval_time_budget_table(train, 25)
    values = np.array([10, 12, 14.0])
    expected = values.mean() + 1.95 * values.std(ddof=1) / math.sqrt(3)
    assert table[("bedroom", "kitchen")] == pytest.approx(expected)
    assert eval_time_budget(_task([5]), table, 25) == round(expected)
    assert eval_time_budget(_task([5], key=("x", "y")), table, 25) == 25
    assert eval_time_budget_table([_task([7])], 25)[("bedroom", "kitchen")] == 7.0


def test_verbal_hard_groups_actions():
    assert verbal_hard([RIGHT, RIGHT, FORWARD]) == "turn 60 degrees right , go forward"
    assert verbal_hard([LEFT, LEFT, LEFT, LEFT]) == "turn 120 degrees left"
    assert verbal_hard([FORWARD, FORWARD, FORWARD, END]) == "go forward 3 steps , stop"
    assert verbal_hard([UP, UP, FORWARD]) == "look up , look up , go forward"
    assert verbal_hard([UP, UP, FORWARD], drop_repeats=True) == "go forward"
    assert verbal_hard([LEFT, IGNORE, DOWN]) == "turn left , look down"
    assert verbal_hard([FORWARD, FIRST_GOAL, FORWARD]) == "go forward , go forward"


def test_verbal_easy_one_phrase_per_action():
    assert verbal_easy([RIGHT, RIGHT, FORWARD]) == "turn right , turn right , go forward"
    assert verbal_easy([FORWARD, IGNORE, END]) == "go forward , stop"
    assert verbal_easy([FORWARD, IGNORE, END], keep_empty=True) == "go forward ,  , stop"


def test_sim_to_agent_mapping():
    triples = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [2, 0, 0], [0, 0, 0]])
    assert sim_to_agent(triples).tolist() == [RIGHT, LEFT, UP, DOWN, FORWARD, END]


def _batch(goal_sets, start="v3", heading=0.0, lengths=(10,)):
    graph = corridor_graph()
    sim = BatchSimulator({"corridor": graph})
    task = AgentTask("1_0", "corridor", start, heading, "find it .", goal_sets, lengths, ("a", "b"), "asknav")
    return EpisodeBatch(sim, ConstantFeatures(), [task], np.array([10]), EnvSettings(), np.random.default_rng(0))


def test_advisor_leads_to_the_nearest_goal():
    # goals at v0 (4.5 m behind) and v5 (3 m ahead, heading 0 faces +y): advice goes forward to v5
    batch = _batch((("v0", "v5"),))
    actions, lengths = advise(batch.sim, batch.goals, batch.subtask, batch.n_subtasks, np.array([True]), 4)
    assert actions[0, : lengths[0]].tolist() == [FORWARD, FORWARD, END]
    # facing away (heading pi): v5 (3 m) is still nearer than v0 (4.5 m), so it turns towards v5
    batch = _batch((("v0", "v5"),), heading=math.pi)
    actions, lengths = advise(batch.sim, batch.goals, batch.subtask, batch.n_subtasks, np.array([True]), 4)
    assert lengths[0] == 4 and actions[0].tolist() == [RIGHT] * 4
    # the agent's own state is untouched
    assert batch.sim.viewpoint_ix.tolist() == [3]


def test_advisor_switches_subtask_with_marker():
    batch = _batch((("v4",), ("v6",)))
    actions, lengths = advise(batch.sim, batch.goals, batch.subtask, batch.n_subtasks, np.array([True]), 4)
    assert actions[0].tolist() == [FORWARD, FIRST_GOAL, FORWARD, FORWARD]
    assert batch.subtask.tolist() == [0]


def test_request_help_prefixes_subgoal_and_spends_budget():
    batch = _batch((("v5",),))
    before = int(batch.queries_unused[0])
    changed = batch.request_help(np.array([True]), ["deviate"])
    assert changed.tolist() == [0]
    assert batch.instructions[0] == "go forward 2 steps , stop . find it ."
    assert batch.queries_unused[0] == before - 1
    assert batch.force(np.array([LEFT])).tolist() == [FORWARD]
    batch.request_help(np.array([True]))
    assert batch.instructions[0].endswith(". find it .") and batch.instructions[0].count(".") == 2


def test_lookahead_compat_switches_the_agents_subtask_at_the_request():
    """Start v3, first goal v4, second v6: the look-ahead crosses v4 while the agent stays at v3."""
    from vnla_tools.agent.env import EnvSettings, EpisodeBatch

    for mode, expected in (("copy", 0), ("compat", 1)):
        graph = corridor_graph()
        sim = BatchSimulator({"corridor": graph})
        task = AgentTask("1_0", "corridor", "v3", 0.0, "find it .", (("v4",), ("v6",)), (10,), ("a", "b"), "explicit")
        batch = EpisodeBatch(
            sim, ConstantFeatures(), [task], np.array([10]), EnvSettings(mp_lookahead=mode), np.random.default_rng(0)
        )
        batch.request_help(np.array([True]))
        assert batch.sim.viewpoint_ix.tolist() == [3]  # the agent has not moved
        assert batch.subtask.tolist() == [expected]
        assert batch.current_goals()[0, 0] == graph.ix("v6" if expected else "v4")
        # a look-ahead that does not reach the first goal leaves the subtask alone in both modes
        far = AgentTask("2_0", "corridor", "v0", 0.0, "find it .", (("v6",), ("v7",)), (10,), ("a", "b"), "explicit")
        batch = EpisodeBatch(
            BatchSimulator({"corridor": graph}),
            ConstantFeatures(),
            [far],
            np.array([10]),
            EnvSettings(mp_lookahead=mode),
            np.random.default_rng(0),
        )
        batch.request_help(np.array([True]))
        assert batch.subtask.tolist() == [0]
