# n6_ring_circle: 6 vessels, ring graph (10 directed edges), circle formation, seed 0.
# Written by the scenario generator (vessel_formation/generators.py); regenerate with
#   ros2 run vessel_formation generate --n 6 --topology ring --shape circle --spacing 15.0 --out FILE
# An ordinary scenario file (see config/paper_formation.yaml for every field).
scenario:
  name: n6_ring_circle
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
    vessel_2: {vessel_1: 1.0, vessel_3: 1.0}
    vessel_3: {vessel_2: 1.0, vessel_4: 1.0}
    vessel_4: {vessel_3: 1.0, vessel_5: 1.0}
    vessel_5: {vessel_4: 1.0, vessel_6: 1.0}
    vessel_6: {vessel_1: 1.0, vessel_5: 1.0}
vessels:
  vessel_1:
    model: cybership2
    initial:
      x_m: 0.548
      y_m: -0.921
      psi_deg: 80.82
      nu: [0.0, 0.0, 0.0]
    offset_m: [0.0, 0.0]
    disturbance_bound: 2.33
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.967
        terms:
        - {amplitude: 0.851, omega_rad_s: 0.278, phase_deg: 38.4}
      - offset: 0.459
        terms:
        - {amplitude: 0.635, omega_rad_s: 0.284, phase_deg: 113.7}
      - offset: -0.497
        terms:
        - {amplitude: 0.443, omega_rad_s: 0.058, phase_deg: 82.7}
  vessel_2:
    model: paper_follower
    initial:
      x_m: -1.297
      y_m: -13.547
      psi_deg: 90.83
      nu: [0.0, 0.0, 0.0]
    offset_m: [0.0, -15.0]
    disturbance_bound: 1.73
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.401
        terms:
        - {amplitude: 0.538, omega_rad_s: 0.057, phase_deg: -135.3}
      - offset: 0.341
        terms:
        - {amplitude: 0.718, omega_rad_s: 0.204, phase_deg: -41.9}
      - offset: 0.497
        terms:
        - {amplitude: 0.492, omega_rad_s: 0.221, phase_deg: 54.2}
  vessel_3:
    model: paper_follower
    initial:
      x_m: 15.02
      y_m: -5.08
      psi_deg: 82.7
      nu: [0.0, 0.0, 0.0]
    offset_m: [14.265848, -4.635255]
    disturbance_bound: 2.1
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.443
        terms:
        - {amplitude: 0.62, omega_rad_s: 0.128, phase_deg: -5.1}
      - offset: 0.779
        terms:
        - {amplitude: 0.947, omega_rad_s: 0.139, phase_deg: 25.8}
      - offset: -0.178
        terms:
        - {amplitude: 0.338, omega_rad_s: 0.134, phase_deg: -39.0}
  vessel_4:
    model: paper_follower
    initial:
      x_m: 10.378
      y_m: 11.044
      psi_deg: 92.46
      nu: [0.0, 0.0, 0.0]
    offset_m: [8.816779, 12.135255]
    disturbance_bound: 2.03
    disturbance:
      type: sum_of_sines
      axes:
      - offset: -0.832
        terms:
        - {amplitude: 0.866, omega_rad_s: 0.247, phase_deg: -93.8}
      - offset: 0.753
        terms:
        - {amplitude: 0.247, omega_rad_s: 0.134, phase_deg: -125.9}
      - offset: -0.05
        terms:
        - {amplitude: 0.419, omega_rad_s: 0.108, phase_deg: -161.3}
  vessel_5:
    model: paper_follower
    initial:
      x_m: -9.199
      y_m: 10.929
      psi_deg: 81.82
      nu: [0.0, 0.0, 0.0]
    offset_m: [-8.816779, 12.135255]
    disturbance_bound: 1.66
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.161
        terms:
        - {amplitude: 0.439, omega_rad_s: 0.218, phase_deg: -108.2}
      - offset: 0.884
        terms:
        - {amplitude: 0.492, omega_rad_s: 0.076, phase_deg: 46.5}
      - offset: 0.427
        terms:
        - {amplitude: 0.276, omega_rad_s: 0.289, phase_deg: -0.0}
  vessel_6:
    model: paper_follower
    initial:
      x_m: -14.565
      y_m: -4.154
      psi_deg: 99.9
      nu: [0.0, 0.0, 0.0]
    offset_m: [-14.265848, -4.635255]
    disturbance_bound: 1.85
    disturbance:
      type: sum_of_sines
      axes:
      - offset: 0.898
        terms:
        - {amplitude: 0.568, omega_rad_s: 0.239, phase_deg: -0.9}
      - offset: 0.059
        terms:
        - {amplitude: 0.829, omega_rad_s: 0.154, phase_deg: 84.4}
      - offset: 0.211
        terms:
        - {amplitude: 0.473, omega_rad_s: 0.079, phase_deg: 82.4}
