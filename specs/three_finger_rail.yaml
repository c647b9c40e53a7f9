# Memo example 2 (CHS Section 5, Figures 5.3-5.4): three circular fingertips on rails 120 degrees
# apart, manipulating an elliptical object. Numbers: docs/interface.md §5.
# Finger i: a prismatic joint along the rail at alpha_i (q_i1 = distance of the fingertip centre
# from the origin), then a revolute joint (q_i2 = the fingertip's absolute rotation angle: the
# finger base angle is 0 and the prismatic joint does not turn the frame).
rollgen: 1
name: three_finger_rail
description: Circular fingertips on rails, elliptical object (memo example 2)
parameters:
  r: 0.15
  m_carriage: 0.2
  m_tip: 0.05
  I_tip: 0.5*m_tip*r^2
  a0: pi/2
  a1: pi/2 + 2*pi/3
  a2: pi/2 + 4*pi/3
mu: 0.5
gravity: [0, 0]
control: {kp: 25, kv: 10, grasp_force: 2.0}
object:
  shape: {ellipse: {a: 0.5, b: 0.35}}
  mass: 1.0
  inertia: 0.1
fingers:
  - name: f0
    joints:
      - {type: prismatic, axis: [cos(a0), sin(a0)], link: {mass: m_carriage, inertia: 0}}
      - {type: revolute, link: {mass: m_tip, inertia: I_tip}}
    tip: {shape: {circle: {r: r}}}
    start: {xi_o: a0, xi_f: a0 + pi, q: [0.5, 0], hold: [q2]}
  - name: f1
    joints:
      - {type: prismatic, axis: [cos(a1), sin(a1)], link: {mass: m_carriage, inertia: 0}}
      - {type: revolute, link: {mass: m_tip, inertia: I_tip}}
    tip: {shape: {circle: {r: r}}}
    start: {xi_o: a1, xi_f: a1 + pi, q: [0.55, 0], hold: [q2]}
  - name: f2
    joints:
      - {type: prismatic, axis: [cos(a2), sin(a2)], link: {mass: m_carriage, inertia: 0}}
      - {type: revolute, link: {mass: m_tip, inertia: I_tip}}
    tip: {shape: {circle: {r: r}}}
    start: {xi_o: a2, xi_f: a2 + pi, q: [0.55, 0], hold: [q2]}
trajectory:
  x: 0.1*sin(t)
  y: 0.05*sin(2*t)
  theta: 0.2*sin(t)
  duration: 4*pi
initial:
  pose: [0, 0, 0]
