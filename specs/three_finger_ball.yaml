# A spatial three-fingered hand of the Salisbury type holding a ball (space: 3). The numbers are
# rollgen's choices, listed in docs/interface.md §7.4; the frames and signs are those of
# docs/interface.md §7.1 and the format is described in specs/README.md ("Spatial hands").
# Finger i (i = 0, 1, 2) stands at 0.08 (cos a_i, sin a_i, 0), a_i = pi/2 + 2 pi i / 3, its base
# frame yawed by a_i + pi (x pointing inward, z up). Joint 1: abduction about z; joint 2: about y
# at the same point; joint 3: about y, 0.06 up the proximal link. Links point along their z axes.
# The fingertip is a sphere r = 0.01 centred 0.05 up the distal link.
rollgen: 1
space: 3
name: three_finger_ball
description: Three 3-joint fingers with spherical tips holding a ball (spatial, Salisbury type)
parameters:
  a0: pi/2                  # finger directions a_i = pi/2 + 2 pi i / 3
  a1: pi/2 + 2*pi/3
  a2: pi/2 + 4*pi/3
  R_base: 0.08              # distance of the finger bases from the palm centre
  r_rod: 0.008              # links are uniform rods of this radius
  m_abd: 0.01               # abduction link: mass at the joint
  I_abd: 1e-6
  m_prox: 0.03              # proximal link
  l_prox: 0.06
  m_dist: 0.02              # distal link, fingertip included
  l_dist: 0.05
  I_prox: m_prox*(3*r_rod^2 + l_prox^2)/12
  J_prox: m_prox*r_rod^2/2
  I_dist: m_dist*(3*r_rod^2 + l_dist^2)/12
  J_dist: m_dist*r_rod^2/2
  r_tip: 0.01
  r_obj: 0.035
  m_obj: 0.1
  I_obj: 2/5*m_obj*r_obj^2
mu: 0.6
gravity: [0, 0, -9.81]
control: {kp: 25, kv: 10, grasp_force: 2.0}
internal_force: heuristic
object:
  shape: {sphere: {r: r_obj}}      # poles along the object's z axis
  mass: m_obj
  inertia: {ixx: I_obj, iyy: I_obj, izz: I_obj}
fingers:
  - name: f0
    base: {xyz: [R_base*cos(a0), R_base*sin(a0), 0], rpy: [0, 0, a0 + pi]}
    joints:
      - {type: revolute, axis: [0, 0, 1],
         link: {mass: m_abd, inertia: {ixx: I_abd, iyy: I_abd, izz: I_abd}}}
      - {type: revolute, axis: [0, 1, 0],
         link: {mass: m_prox, com: [0, 0, l_prox/2], inertia: {ixx: I_prox, iyy: I_prox, izz: J_prox}}}
      - {type: revolute, origin: {xyz: [0, 0, l_prox]}, axis: [0, 1, 0],
         link: {mass: m_dist, com: [0, 0, l_dist/2], inertia: {ixx: I_dist, iyy: I_dist, izz: J_dist}}}
    tip:
      shape: {sphere: {r: r_tip}}            # poles along the distal link
      mount: {xyz: [0, 0, l_dist]}
    start: {xi_o: [a0, 0], xi_f: [0, 0.92], q: [0, -0.08, 1.0], hold: [u_o, v_o]}
  - name: f1
    base: {xyz: [R_base*cos(a1), R_base*sin(a1), 0], rpy: [0, 0, a1 + pi]}
    joints:
      - {type: revolute, axis: [0, 0, 1],
         link: {mass: m_abd, inertia: {ixx: I_abd, iyy: I_abd, izz: I_abd}}}
      - {type: revolute, axis: [0, 1, 0],
         link: {mass: m_prox, com: [0, 0, l_prox/2], inertia: {ixx: I_prox, iyy: I_prox, izz: J_prox}}}
      - {type: revolute, origin: {xyz: [0, 0, l_prox]}, axis: [0, 1, 0],
         link: {mass: m_dist, com: [0, 0, l_dist/2], inertia: {ixx: I_dist, iyy: I_dist, izz: J_dist}}}
    tip:
      shape: {sphere: {r: r_tip}}            # poles along the distal link
      mount: {xyz: [0, 0, l_dist]}
    start: {xi_o: [a1, 0], xi_f: [0, 0.92], q: [0, -0.08, 1.0], hold: [u_o, v_o]}
  - name: f2
    base: {xyz: [R_base*cos(a2), R_base*sin(a2), 0], rpy: [0, 0, a2 + pi]}
    joints:
      - {type: revolute, axis: [0, 0, 1],
         link: {mass: m_abd, inertia: {ixx: I_abd, iyy: I_abd, izz: I_abd}}}
      - {type: revolute, axis: [0, 1, 0],
         link: {mass: m_prox, com: [0, 0, l_prox/2], inertia: {ixx: I_prox, iyy: I_prox, izz: J_prox}}}
      - {type: revolute, origin: {xyz: [0, 0, l_prox]}, axis: [0, 1, 0],
         link: {mass: m_dist, com: [0, 0, l_dist/2], inertia: {ixx: I_dist, iyy: I_dist, izz: J_dist}}}
    tip:
      shape: {sphere: {r: r_tip}}            # poles along the distal link
      mount: {xyz: [0, 0, l_dist]}
    start: {xi_o: [a2, 0], xi_f: [0, 0.92], q: [0, -0.08, 1.0], hold: [u_o, v_o]}
trajectory:
  x: 0.01*sin(t)
  y: 0.01*(1 - cos(t))
  z: 0.09 + 0.005*sin(2*t)
  roll: 0.1*sin(2*t)
  pitch: 0.15*sin(t)
  yaw: 0.25*sin(t)
  duration: 2*pi
initial:
  pose: {position: [0, 0, 0.09], quaternion: [1, 0, 0, 0]}
  velocity: {v: [0, 0, 0], omega: [0, 0, 0]}
