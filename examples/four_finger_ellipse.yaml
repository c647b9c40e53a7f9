# Example: a planar hand with four fingers (four contacts) holding an ellipse, in a vertical plane
# under gravity, for measuring the optimal internal force on more than three contacts. The frames
# and signs are those of docs/interface.md §1; the format is described in specs/README.md.
# Finger i (i = 0..3) stands at R_base (cos a_i, sin a_i), a_i = i pi/2 (right, top, left,
# bottom), its base angle a_i + pi (link 1 points at the object at q1 = 0). Two revolute joints,
# links of 0.05 and 0.04 m (uniform rods, the distal one including the fingertip), a circular
# fingertip r = 0.01 centred at the end of link 2. Each contact starts at the end of an axis of
# the ellipse (xi_o = a_i held); all four elbows are bent the same way round (a pinwheel), so
# q2 stays between about 1.5 and 2.25 rad along the motion (cond J-bar below 3.3), far from the
# stretched (q2 = 0) and folded (q2 = pi) singularities.
# Units: metres, kilograms, kg m^2, radians, seconds.
# Try: rollgen validate examples/four_finger_ellipse.yaml; rollgen simulate examples/four_finger_ellipse.yaml --internal-force optimal
rollgen: 1
name: four_finger_ellipse
description: Four 2-link fingers with circular tips holding an ellipse under gravity (planar, four contacts)
parameters:
  a0: 0                     # finger directions a_i = i pi / 2
  a1: pi/2
  a2: pi
  a3: 3*pi/2
  R_base: 0.1               # distance of the finger bases from the object's start position
  l_prox: 0.05              # proximal link
  m_prox: 0.03
  I_prox: m_prox*l_prox^2/12
  l_dist: 0.04              # distal link, fingertip included
  m_dist: 0.02
  I_dist: m_dist*l_dist^2/12
  r_tip: 0.01
  m_obj: 0.1
  I_obj: m_obj*(0.04^2 + 0.03^2)/4   # uniform elliptical plate, a = 0.04, b = 0.03
mu: 0.5
gravity: [0, -9.81]
control: {kp: 25, kv: 10, grasp_force: 2.0}
internal_force: heuristic
object:
  shape: {ellipse: {a: 0.04, b: 0.03}}
  mass: m_obj
  inertia: I_obj
fingers:
  - name: f0
    base: {position: [R_base*cos(a0), R_base*sin(a0)], angle: a0 + pi}
    joints:
      - {type: revolute, link: {length: l_prox, mass: m_prox, com: l_prox/2, inertia: I_prox}}
      - {type: revolute, link: {length: l_dist, mass: m_dist, com: l_dist/2, inertia: I_dist}}
    tip: {shape: {circle: {r: r_tip}}}
    start: {xi_o: a0, xi_f: -1.16, q: [-0.82, 1.98], hold: [xi_o]}
  - name: f1
    base: {position: [R_base*cos(a1), R_base*sin(a1)], angle: a1 + pi}
    joints:
      - {type: revolute, link: {length: l_prox, mass: m_prox, com: l_prox/2, inertia: I_prox}}
      - {type: revolute, link: {length: l_dist, mass: m_dist, com: l_dist/2, inertia: I_dist}}
    tip: {shape: {circle: {r: r_tip}}}
    start: {xi_o: a1, xi_f: -0.97, q: [-0.72, 1.70], hold: [xi_o]}
  - name: f2
    base: {position: [R_base*cos(a2), R_base*sin(a2)], angle: a2 + pi}
    joints:
      - {type: revolute, link: {length: l_prox, mass: m_prox, com: l_prox/2, inertia: I_prox}}
      - {type: revolute, link: {length: l_dist, mass: m_dist, com: l_dist/2, inertia: I_dist}}
    tip: {shape: {circle: {r: r_tip}}}
    start: {xi_o: a2, xi_f: -1.16, q: [-0.82, 1.98], hold: [xi_o]}
  - name: f3
    base: {position: [R_base*cos(a3), R_base*sin(a3)], angle: a3 + pi}
    joints:
      - {type: revolute, link: {length: l_prox, mass: m_prox, com: l_prox/2, inertia: I_prox}}
      - {type: revolute, link: {length: l_dist, mass: m_dist, com: l_dist/2, inertia: I_dist}}
    tip: {shape: {circle: {r: r_tip}}}
    start: {xi_o: a3, xi_f: -0.97, q: [-0.72, 1.70], hold: [xi_o]}
trajectory:
  x: 0.01*sin(t)
  y: 0.005*sin(2*t)
  theta: 0.15*sin(t)
  duration: 2*pi
initial:
  pose: [0, 0, 0]
  velocity: [0, 0, 0]
