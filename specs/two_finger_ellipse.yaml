# Memo example 1 (CHS Section 5, Figures 5.1-5.2): two 2-link fingers with elliptical
# fingertips manipulating an elliptical object. Numbers: docs/interface.md §5.
rollgen: 1
name: two_finger_ellipse
description: Elliptical fingertips on an elliptical object (memo example 1)
parameters:
  L: 1.0            # link length
  m_link: 0.1       # uniform rod
  I_link: m_link*L^2/12
mu: 0.5
gravity: [0, 0]
control: {kp: 25, kv: 10, grasp_force: 2.0}
object:
  shape: {ellipse: {a: 0.6, b: 0.4}}
  mass: 1.0
  inertia: 0.1
fingers:
  - name: left
    base: {position: [-1.0, 0.0], angle: 0}
    joints:
      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
    tip:
      shape: {ellipse: {a: 0.2, b: 0.1}}   # centred at the end of link 2, major axis along it
    start: {xi_o: pi, xi_f: -0.2, q: [2.24, -1.87], hold: [xi_o]}
  - name: right
    base: {position: [1.0, 0.0], angle: 0}
    joints:
      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
    tip:
      shape: {ellipse: {a: 0.2, b: 0.1}}
    start: {xi_o: 0, xi_f: 0.27, q: [0.71, 1.93], hold: [xi_o]}
trajectory:
  x: 0.1*cos(t)
  y: 1.2 + 0.1*sin(t)
  theta: 0.2*sin(t)
  duration: 4*pi
initial:
  pose: [0.1, 1.2, 0]
  velocity: [0, 0, 0]
