# Example: the memo's two-finger hand (specs/two_finger_ellipse.yaml) with the four optional planar
# features: joint origins off the link axis, a friction coefficient per finger, fingertips with mass
# and inertia, and an object whose centre of mass is off its shape's centre -- under gravity.
# Try: rollgen validate examples/two_finger_offset_joints.yaml; rollgen simulate examples/two_finger_offset_joints.yaml
rollgen: 1
name: two_finger_offset_joints
description: The memo's two-finger hand with offset joints, per-finger mu, heavy fingertips and an off-centre object mass
parameters:
  L: 1.0            # link length
  m_link: 0.1       # uniform rod
  I_link: m_link*L^2/12
  m_tip: 0.05       # fingertip body
  I_tip: 0.0002     # about its centre of mass
  m_obj: 0.2
mu: 0.5
gravity: [0, -9.81]
control: {kp: 25, kv: 10, grasp_force: 2.0, mu_margin: 0.05, f_min: 0.1}
internal_force: optimal   # the weight is carried by friction: least-norm squeeze inside each cone
object:
  shape: {ellipse: {a: 0.6, b: 0.4}}
  com: [0.05, -0.04]        # the centre of mass in the ellipse's coordinates; X is its pose
  mass: m_obj
  inertia: 0.03             # about the centre of mass
fingers:
  - name: left
    base: {position: [-1.0, 0.0], angle: 0}
    mu: 0.35                # a slippery fingertip
    joints:
      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
      - {type: revolute, origin: {position: [0, -0.06], angle: -0.15},   # the knuckle sits below link 1's axis
         link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
    tip:
      shape: {ellipse: {a: 0.2, b: 0.1}}
      mass: m_tip
      com: [0.03, 0.01]     # in the fingertip frame
      inertia: I_tip
    start: {xi_o: pi, xi_f: -0.2, q: [2.24, -1.87], hold: [xi_o]}
  - name: right
    base: {position: [1.0, 0.0], angle: 0}
    mu: 0.8                 # a rubber fingertip
    joints:
      - {type: revolute, link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
      - {type: revolute, origin: {position: [0, 0.06], angle: 0.15},
         link: {length: L, mass: m_link, com: L/2, inertia: I_link}}
    tip:
      shape: {ellipse: {a: 0.2, b: 0.1}}
      mass: m_tip
      com: [0.03, -0.01]
      inertia: I_tip
    start: {xi_o: 0, xi_f: 0.27, q: [0.71, 1.93], hold: [xi_o]}
trajectory:
  x: 0.1*cos(t)
  y: 1.2 + 0.1*sin(t)
  theta: 0.2*sin(t)
  duration: 4*pi
initial:
  pose: [0.1, 1.2, 0]
  velocity: [0, 0, 0]
