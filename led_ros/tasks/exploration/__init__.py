"""Khepera exploration (the paper's first task): visit as many 10 x 10 cm cells as possible."""

from led_ros.tasks.definition import ClaimTest, TaskDefinition, TaskReport
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.worlds.arena import make_trials

_BEATS = "E&D beats E and D in both tasks (p < .01)"
_LATERALISED = "E robots are lateralised while D and E&D robots are not (Table 1; level ours: p < .01)"

TASK = TaskDefinition(
    name="exploration",
    world=ExplorationConfig,
    make_trials=make_trials,
    fast_engine_ref="led_ros.tasks.exploration.fast_engine:FastExplorationEngine",
    pymunk_engine_ref="led_ros.tasks.exploration.pymunk_engine:PymunkExplorationEngine",
    ros_layout_ref="led_ros.messages:IRRingLayout",
    demonstrator_ref="led_ros.tasks.exploration.ros:demonstrator_policy",
    report=TaskReport(
        title="Exploration (Table 1)", fitness_label="cells visited", digits=2,
        cylinders=(("tab:red", "cylinder_radius"),), lateralisation=True, reference_d="d-offline",
        claims=(
            ClaimTest(1, _BEATS, "exploration: E&D vs E", "mean", "ed", "e", True, 0.01),
            ClaimTest(1, _BEATS, "exploration: E&D vs D", "mean", "ed", "d-offline", True, 0.01),
            ClaimTest(3, _LATERALISED, "exploration turns: E vs D offline", "lateralisation", "e", "d-offline",
                      True, 0.01, paper_level=False),
            ClaimTest(3, _LATERALISED, "exploration turns: E vs E&D", "lateralisation", "e", "ed", True, 0.01,
                      paper_level=False),
            # Table 1: E&D turns 0.88 % of the time to its preferred side, D 11.72 %.
            ClaimTest(3, _LATERALISED, "exploration turns: E&D vs D offline", "lateralisation", "ed", "d-offline",
                      False, 0.01, paper_level=False),
        ),
        # Table 1: the best robot and the mean of the 10 replications' best, for the paper's D mode.
        paper_columns=(
            ("paper best / mean of 10", {"e": "60.65 / 55.09", "d-offline": "51.36 / 44.25", "ed": "61.90 / 61.28"}),
            ("paper turns best / mean of 10", {"e": "100.0 / 90.94", "d-offline": "2.4 / 11.72", "ed": "0.8 / 0.88"}),
        ),
        note="The paper's D row is its better mode (offline). Turns: 100 |L - R| / (L + R) over "
             "obstacle-avoidance turns (see led_ros/analysis.py).",
        failure_below=50.0,  # issue 27: E's stuck seeds score 45 to 47 cells, its others 59 to 62
    ),
    campaign_cost={"e": 3.0, "ed": 3.4, "d-offline": 0.4, "d-online": 0.4, "d-then-e": 1.7},
    in_paper=True,
)
