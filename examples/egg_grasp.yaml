# Example: a general parametric object curve (not an ellipse, not arc length) in the memo's two-finger hand.
# The object boundary is (0.6 cos u, 0.4 sin u + 0.04 sin 2u): convex (curvature 0.91..5.9), counter-clockwise.
# Try: rollgen validate examples/egg_grasp.yaml; rollgen simulate examples/egg_grasp.yaml --plot
rollgen: 1
name: egg_grasp
description: The memo's two-finger hand holding an egg-shaped object given as a parametric curve
parameters:
  L: 1.0            # link length
  m_link: 0.1       # uniform rod
  I_link: m_link*L^2/12
mu: 0.5
gravity: [0, 0]
control: {kp: 25, kv: 10, grasp_force: 2.0}
object:
  shape: {curve: {x: "0.6*cos(u)", y: "0.4*sin(u) + 0.04*sin(2*u)", parameter: u}}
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
