"""The per-episode record written by ``vnla evaluate`` (``episodes.parquet``) and read by metrics/report.

One row per (task, seed). Every metric of ``spec/metrics.md`` is a function of these columns
alone, so no graph is needed to score or report a run. Subtask lists have one entry per
subtask in priority order (one entry for original AskNav/NoRoom tasks).
"""

from __future__ import annotations

import pyarrow as pa

EPISODE_SCHEMA = pa.schema(
    [
        ("task_id", pa.string()),  # instr_id of the task
        ("scan", pa.string()),
        ("split", pa.string()),  # e.g. test_seen
        ("seed", pa.int64()),
        ("policy", pa.string()),  # model | teacher | random-walk | ...
        ("task_type", pa.string()),  # asknav | noroom | explicit | implicit | noroom_mp
        ("n_subtasks", pa.int64()),
        ("trajectory", pa.list_(pa.string())),  # viewpoints p_0 .. p_T (start first)
        ("rooms", pa.list_(pa.string())),  # room label letter of each trajectory point
        ("regions", pa.list_(pa.int64())),  # region index of each trajectory point (-1 unknown)
        ("step_lengths", pa.list_(pa.float64())),  # graph distance d(p_t, p_t+1), T entries
        ("goal_viewpoints", pa.list_(pa.list_(pa.string()))),  # [subtask] goal viewpoints
        ("goal_dists", pa.list_(pa.list_(pa.float64()))),  # [subtask][t] min graph distance p_t -> goals
        ("goal_rooms", pa.list_(pa.string())),  # [subtask] room letter shared by the goals ("" if mixed)
        ("goal_regions", pa.list_(pa.list_(pa.int64()))),  # [subtask] region indices of the goals
        ("actions", pa.list_(pa.int64())),  # executed agent nav actions (vnla_tools.nav.actions), T entries
        ("ask_steps", pa.list_(pa.int64())),  # time steps (0-based) at which help was requested
        ("ask_reasons", pa.list_(pa.string())),  # asking-teacher reason at each ask step (parallel to ask_steps)
        ("time_budget", pa.int64()),
        ("ask_budget", pa.int64()),
        ("reference_path", pa.list_(pa.string())),  # teacher's shortest path through the subtasks in order
        ("reference_length", pa.float64()),  # its length in metres
        ("reference_dists", pa.list_(pa.list_(pa.float64()))),  # [t][k] d(p_t, reference_path[k]) for nDTW
        ("short_path_length", pa.int64()),  # implicit tasks: teacher actions start->near->far, else -1
        ("long_path_length", pa.int64()),  # implicit tasks: teacher actions start->far->near, else -1
        (
            "subtask_completion",
            pa.list_(pa.int64()),
        ),  # [subtask] step completed in priority order within the run's success radius, -1 = not (agent.multipriority.ordered_completion)
    ]
)

EPISODE_COLUMNS = tuple(EPISODE_SCHEMA.names)
