"""marXbot positioning with heading (the paper's second task): reach the pose behind red that faces blue."""

from led_ros.tasks.definition import ClaimTest, TaskDefinition, TaskReport
from led_ros.tasks.positioning.world import PositioningConfig, make_post_trials, make_trials

_BEATS = "E&D beats E and D in both tasks (p < .01)"
_CLOSER = "E&D acts closer to the demonstrator than D in positioning (Figure 6; level ours: p < .05)"
_END_BEATS = "E&D beats E and D at the end of training in positioning (p < .01)"
_FARTHER = "E acts farther from the demonstrator than D and E&D in positioning (Figure 6; level ours: p < .05)"

TASK = TaskDefinition(
    name="positioning",
    world=PositioningConfig,
    make_trials=make_trials,
    fast_engine_ref="led_ros.tasks.positioning.fast_engine:FastPositioningEngine",
    pymunk_engine_ref="led_ros.tasks.positioning.pymunk_engine:PymunkPositioningEngine",
    ros_layout_ref="led_ros.tasks.positioning.ros:PositioningLayout",
    demonstrator_ref="led_ros.tasks.positioning.ros:demonstrator_policy",
    report=TaskReport(
        title="Positioning with heading (Figures 5 and 6)", fitness_label="fitness (1 - dP)(1 - dO)", digits=3,
        cylinders=(("tab:red", "red_radius"), ("tab:blue", "blue_radius")),
        zoom_on_scene=True, same_trial_for_all=True, reference_d="d-online",
        claims=(
            ClaimTest(1, _BEATS, "positioning: E&D vs E", "mean", "ed", "e", True, 0.01),
            ClaimTest(1, _BEATS, "positioning: E&D vs D", "mean", "ed", "d-online", True, 0.01),
            ClaimTest(2, "E beats D in positioning (p < .05)", "positioning: E vs D online", "mean", "e", "d-online",
                      True, 0.05),
            ClaimTest(4, "E&D is above the demonstrator in positioning (p < .01)",
                      "positioning: E&D vs demonstrator", "mean", "ed", "demonstrator", True, 0.01),
            ClaimTest(5, _CLOSER, "positioning action difference: E&D vs D online", "action_difference", "ed",
                      "d-online", False, 0.05, paper_level=False),
            ClaimTest(6, _END_BEATS, "positioning at the end of training: E&D vs E", "final", "ed", "e", True, 0.01),
            ClaimTest(6, _END_BEATS, "positioning at the end of training: E&D vs D", "final", "ed", "d-online", True,
                      0.01),
            ClaimTest(7, "E and D differ at the end of training in positioning (p < .01)",
                      "positioning at the end of training: E vs D online", "final", "e", "d-online", None, 0.01),
            ClaimTest(8, _FARTHER, "positioning action difference: E vs D online", "action_difference", "e",
                      "d-online", True, 0.05, paper_level=False),
            ClaimTest(8, _FARTHER, "positioning action difference: E vs E&D", "action_difference", "e", "ed", True,
                      0.05, paper_level=False),
        ),
        paper_columns=(("paper", {"demonstrator": "0.79 over 500 trials"}),),
        post_protocol="the paper's 180-trial systematic protocol",
        note="The paper's D is its better mode here (online).",
        # Defined before any run under the calibrated task: half the demonstrator's score.
        failure_below_demonstrator=0.5,
    ),
    campaign_cost={"e": 1.0, "ed": 1.3, "d-offline": 0.3, "d-online": 0.3, "d-then-e": 0.65},
    in_paper=True,
    demonstrator_reads_state=True,
    post_trials=make_post_trials,
)
