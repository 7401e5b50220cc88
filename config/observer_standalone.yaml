# Parameters of the observer on your own vessel's topics (no scenario file), e.g.
#
#   ros2 run vessel_formation observer --ros-args -r __ns:=/boat \
#     --params-file config/observer_standalone.yaml \
#     -r odom:=/boat/nav/odom -r control_wrench:=/boat/thrust_cmd
#
# The node subscribes to the relative topics `odom` (nav_msgs/Odometry, twist in the child
# frame as REP-105 says) and `control_wrench` (geometry_msgs/WrenchStamped, the wrench applied
# from its stamp until the next one) and publishes `disturbance_estimate` (WrenchStamped,
# stamped with the odometry stamp, in the odometry's child frame) and /diagnostics.
# Every parameter, with its meaning: docs/observer_on_your_vessel.md.
/**/observer:
  ros__parameters:
    # a model preset (cybership2, cybership2_skjetne, otter, paper_follower) or a model YAML
    # file such as config/models/example_model.yaml
    model: paper_follower
    # tsmo, tsmo_sign, nonlinear, nonlinear_sign, ecdo, ftdo or an installed plugin; the
    # gains below are the method's (here the paper's TSMO gains, Section IV-A)
    method: tsmo
    ke1: 275.0
    ke2: 100.25
    ke3: 0.25
    p: 97
    q: 101
    eps: 0.001
    # or take the method and gains from a gains file written by `tune` (docs/tuning.md):
    # gains_file: results/tune/gains.yaml
    lag_compensation: true
    # messages out of order by less than this are reordered [s of stamp time]; each
    # estimate comes this much after its odometry (0: on arrival, nothing reordered)
    reorder_window_s: 0.05
    # warn when odometry has come for this long without any command [s]
    command_timeout_s: 5.0
    # reliable, or best_effort to match a best-effort (sensor data) publisher
    input_reliability: reliable
    diagnostics_period_s: 1.0
