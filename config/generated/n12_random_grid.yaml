# n12_random_grid: 12 vessels, random graph (51 directed edges), grid formation, seed 7.
# Written by the scenario generator (vessel_formation/generators.py); regenerate with
#   ros2 run vessel_formation generate --n 12 --topology random --shape grid --weights random --seed 7 --follower-models paper_follower:8,cybership2:3 --out FILE
# An ordinary scenario file (see config/paper_formation.yaml for every field).
scenario:
  name: n12_random_grid
  duration_s: 60.0
  rate_hz: 100.0
  substeps: 4
  lag_compensation: true
  metrics: {tol_n: 0.001, ss_start_s: 10.0}
reference:
  type: line
  start: [0.0, 0.0]
  course_deg: 90.0
  speed_m_s: 0.2
controller:
  kp: [15.0, 15.0, 5.0]
  ki: [1.0, 1.0, 0.5]
  kd: [30.0, 30.0, 6.0]
  tau_max: [50.0, 50.0, 20.0]
  feedforward: false
observers:
  default: tsmo
  nonlinear_sign: {ke1: 275.0, ke2: 100.25, ke3: 0.25, p: 97, q: 101, eps: 0.001}
  tsmo_sign: {ke1: 275.0, ke2: 100.25, ke3: 0.25, p: 97, q: 101, eps: 0.001}
  nonlinear: {ke1: 275.0, ke2: 100.25, ke3: 0.25, p: 97, q: 101, eps: 0.001}
  tsmo: {ke1: 275.0, ke2: 100.25, ke3: 0.25, p: 97, q: 101, eps: 0.001}
  ecdo: {k0: 20.0}
  ftdo: {L: 1.0, lambda0: 1.5, lambda1: 1.1}
graph:
  leader: vessel_1
  neighbours:
    vessel_2: {vessel_1: 1.408, vessel_3: 0.859, vessel_4: 1.104, vessel_11: 0.645, vessel_12: 1.952}
    vessel_3: {vessel_2: 0.859, vessel_5: 0.823, vessel_6: 1.508, vessel_7: 0.951, vessel_10: 1.811}
    vessel_4: {vessel_1: 1.457, vessel_2: 1.104, vessel_7: 1.493, vessel_8: 0.697, vessel_9: 1.768, vessel_10: 1.917,
      vessel_12: 1.856}
    vessel_5: {vessel_3: 0.823, vessel_6: 1.355, vessel_7: 0.718, vessel_9: 0.789, vessel_11: 1.892,
      vessel_12: 1.328}
    vessel_6: {vessel_3: 1.508, vessel_5: 1.355, vessel_8: 0.771}
    vessel_7: {vessel_3: 0.951, vessel_4: 1.493, vessel_5: 0.718, vessel_8: 1.826, vessel_9: 1.462}
    vessel_8: {vessel_4: 0.697, vessel_6: 0.771, vessel_7: 1.826, vessel_11: 1.355}
    vessel_9: {vessel_1: 1.515, vessel_4: 1.768, vessel_5: 0.789, vessel_7: 1.462, vessel_11: 1.064}
    vessel_10: {vessel_1: 0.726, vessel_3: 1.811, vessel_4: 1.917}
    vessel_11: {vessel_1: 1.16, vessel_2: 0.645, vessel_5: 1.892, vessel_8: 1.355, vessel_9: 1.064}
    vessel_12: {vessel_2: 1.952, vessel_4: 1.856, vessel_5: 1.328}
vessels:
  vessel_1:
    model: cybership2
    initial:
      x_m: -0.356
      y_m: -1.042
      psi_deg: 80.76
      nu: [0.0, 0.0, 0.0]
    offset_m: [0.0, 0.0]
    disturbance_bound: 1.74
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.752
        terms:
        - {amplitude: 0.574, omega_rad_s: 0.187, phase_deg: -64.0}
      - offset: 0.503
        terms:
        - {amplitude: 0.22, omega_rad_s: 0.143, phase_deg: -169.1}
      - offset: -0.377
        terms:
        - {amplitude: 0.487, omega_rad_s: 0.214, phase_deg: -25.8}
  vessel_2:
    model: paper_follower
    initial:
      x_m: 10.095
      y_m: 1.491
      psi_deg: 86.88
      nu: [0.0, 0.0, 0.0]
    offset_m: [10.0, 0.0]
    disturbance_bound: 1.95
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.181
        terms:
        - {amplitude: 0.747, omega_rad_s: 0.139, phase_deg: 6.9}
      - offset: 0.53
        terms:
        - {amplitude: 0.927, omega_rad_s: 0.088, phase_deg: 156.0}
      - offset: -0.495
        terms:
        - {amplitude: 0.401, omega_rad_s: 0.253, phase_deg: -130.8}
  vessel_3:
    model: paper_follower
    initial:
      x_m: -10.324
      y_m: 1.261
      psi_deg: 80.29
      nu: [0.0, 0.0, 0.0]
    offset_m: [-10.0, 0.0]
    disturbance_bound: 1.56
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.257
        terms:
        - {amplitude: 0.834, omega_rad_s: 0.178, phase_deg: 81.3}
      - offset: -0.547
        terms:
        - {amplitude: 0.359, omega_rad_s: 0.141, phase_deg: -115.4}
      - offset: -0.154
        terms:
        - {amplitude: 0.479, omega_rad_s: 0.193, phase_deg: -57.6}
  vessel_4:
    model: paper_follower
    initial:
      x_m: 19.086
      y_m: 1.808
      psi_deg: 88.89
      nu: [0.0, 0.0, 0.0]
    offset_m: [20.0, 0.0]
    disturbance_bound: 2.03
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.961
        terms:
        - {amplitude: 0.612, omega_rad_s: 0.18, phase_deg: 142.8}
      - offset: 0.486
        terms:
        - {amplitude: 0.665, omega_rad_s: 0.157, phase_deg: 136.1}
      - offset: -0.088
        terms:
        - {amplitude: 0.469, omega_rad_s: 0.067, phase_deg: -25.2}
  vessel_5:
    model: paper_follower
    initial:
      x_m: 0.078
      y_m: -8.196
      psi_deg: 85.02
      nu: [0.0, 0.0, 0.0]
    offset_m: [0.0, -10.0]
    disturbance_bound: 2.06
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.612
        terms:
        - {amplitude: 0.741, omega_rad_s: 0.229, phase_deg: 46.7}
      - offset: 0.943
        terms:
        - {amplitude: 0.466, omega_rad_s: 0.15, phase_deg: -107.0}
      - offset: -0.449
        terms:
        - {amplitude: 0.185, omega_rad_s: 0.279, phase_deg: 122.5}
  vessel_6:
    model: paper_follower
    initial:
      x_m: 8.45
      y_m: -9.585
      psi_deg: 89.58
      nu: [0.0, 0.0, 0.0]
    offset_m: [10.0, -10.0]
    disturbance_bound: 1.39
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.189
        terms:
        - {amplitude: 0.727, omega_rad_s: 0.127, phase_deg: 166.1}
      - offset: -0.068
        terms:
        - {amplitude: 0.702, omega_rad_s: 0.209, phase_deg: -113.8}
      - offset: -0.438
        terms:
        - {amplitude: 0.265, omega_rad_s: 0.241, phase_deg: 113.5}
  vessel_7:
    model: paper_follower
    initial:
      x_m: -9.08
      y_m: -11.547
      psi_deg: 98.27
      nu: [0.0, 0.0, 0.0]
    offset_m: [-10.0, -10.0]
    disturbance_bound: 1.94
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.604
        terms:
        - {amplitude: 0.902, omega_rad_s: 0.181, phase_deg: 149.6}
      - offset: -0.907
        terms:
        - {amplitude: 0.224, omega_rad_s: 0.055, phase_deg: -89.0}
      - offset: -0.251
        terms:
        - {amplitude: 0.175, omega_rad_s: 0.192, phase_deg: -166.0}
  vessel_8:
    model: paper_follower
    initial:
      x_m: 20.362
      y_m: -11.336
      psi_deg: 93.56
      nu: [0.0, 0.0, 0.0]
    offset_m: [20.0, -10.0]
    disturbance_bound: 1.96
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.958
        terms:
        - {amplitude: 0.448, omega_rad_s: 0.285, phase_deg: 13.8}
      - offset: 0.623
        terms:
        - {amplitude: 0.726, omega_rad_s: 0.203, phase_deg: -111.1}
      - offset: 0.074
        terms:
        - {amplitude: 0.116, omega_rad_s: 0.25, phase_deg: 165.6}
  vessel_9:
    model: paper_follower
    initial:
      x_m: 1.416
      y_m: -21.797
      psi_deg: 86.77
      nu: [0.0, 0.0, 0.0]
    offset_m: [0.0, -20.0]
    disturbance_bound: 1.6
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.364
        terms:
        - {amplitude: 0.29, omega_rad_s: 0.207, phase_deg: 107.1}
      - offset: -0.373
        terms:
        - {amplitude: 0.89, omega_rad_s: 0.249, phase_deg: -133.5}
      - offset: 0.267
        terms:
        - {amplitude: 0.453, omega_rad_s: 0.099, phase_deg: 26.5}
  vessel_10:
    model: cybership2
    initial:
      x_m: 10.555
      y_m: -19.563
      psi_deg: 81.92
      nu: [0.0, 0.0, 0.0]
    offset_m: [10.0, -20.0]
    disturbance_bound: 1.59
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.322
        terms:
        - {amplitude: 0.706, omega_rad_s: 0.256, phase_deg: 109.3}
      - offset: -0.346
        terms:
        - {amplitude: 0.778, omega_rad_s: 0.267, phase_deg: 141.5}
      - offset: -0.338
        terms:
        - {amplitude: 0.111, omega_rad_s: 0.213, phase_deg: -102.7}
  vessel_11:
    model: cybership2
    initial:
      x_m: -9.745
      y_m: -18.221
      psi_deg: 87.59
      nu: [0.0, 0.0, 0.0]
    offset_m: [-10.0, -20.0]
    disturbance_bound: 1.25
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.494
        terms:
        - {amplitude: 0.565, omega_rad_s: 0.214, phase_deg: -143.6}
      - offset: -0.239
        terms:
        - {amplitude: 0.307, omega_rad_s: 0.216, phase_deg: 119.0}
      - offset: -0.123
        terms:
        - {amplitude: 0.249, omega_rad_s: 0.185, phase_deg: -102.6}
  vessel_12:
    model: cybership2
    initial:
      x_m: 18.99
      y_m: -20.681
      psi_deg: 89.15
      nu: [0.0, 0.0, 0.0]
    offset_m: [20.0, -20.0]
    disturbance_bound: 2.39
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.837
        terms:
        - {amplitude: 0.802, omega_rad_s: 0.195, phase_deg: -72.1}
      - offset: -0.845
        terms:
        - {amplitude: 0.811, omega_rad_s: 0.083, phase_deg: -132.0}
      - offset: -0.369
        terms:
        - {amplitude: 0.133, omega_rad_s: 0.277, phase_deg: -83.1}
