# Example vessel model file for vessel_formation (read with yaml.safe_load only).
#
# Reference it from a scenario as   model: {file: models/example_model.yaml}
# (a relative path is resolved against the directory of the file that references it).
#
# Model, eq. (5) of Xiao, Yang, Huo (IEEE TIE 2017):
#     M nu_dot + C(nu) nu + D(nu) nu + g(eta) = tau + tau_d,   nu = [u, v, r] (body frame)
# C(nu) is derived from M (Fossen's 3-DOF form) and g(eta) = 0, so only M and D are given.
# Damping:  D(nu) = D0 + |u| D_abs_u + u^2 D_uu + |v| D_abs_v + |r| D_abs_r
# Every matrix is 3x3 (rows/columns surge, sway, yaw). D_abs_u, D_uu, D_abs_v and D_abs_r may
# be left out (they default to zero); they are written out here to show the full format.
#
# This file is the paper's follower, eqs. (36)-(39), the same numbers as the preset
# `paper_follower`: M = diag(15, 22, 2.5), D = diag(25, 25, 15) (constant, linear damping),
# hence C(nu) = [[0, 0, -22 v], [0, 0, 15 u], [22 v, -15 u, 0]] (37).

name: example_follower

# Inertia including added mass, symmetric positive definite [kg, kg*m; kg*m, kg*m^2].
M:
  - [15.0, 0.0, 0.0]
  - [0.0, 22.0, 0.0]
  - [0.0, 0.0, 2.5]

# Constant (linear) damping [N*s/m, N*s/rad; N*s, N*m*s/rad].
D0:
  - [25.0, 0.0, 0.0]
  - [0.0, 25.0, 0.0]
  - [0.0, 0.0, 15.0]

# Coefficients of |u| (surge speed magnitude).
D_abs_u:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]

# Coefficients of u^2 (e.g. CyberShip II has 5.8664 in the surge entry).
D_uu:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]

# Coefficients of |v| (sway speed magnitude).
D_abs_v:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]

# Coefficients of |r| (yaw rate magnitude).
D_abs_r:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
