# Example: a general parametric surface as the object of the spatial three-finger hand of
# specs/three_finger_ball.yaml (space: 3; format: specs/README.md "Spatial hands"; frames and signs:
# docs/interface.md §7.1). The object is an egg, a solid of revolution about its z axis with the
# meridian (rho(v), h sin v), rho(v) = r cos v (1 + k sin v), v the latitude in [-pi/2, pi/2]:
# wider above the equator. Its parameters are named lon, lat (any names work) and ordered so that
# c_lon x c_lat points outward. For a uniform egg of mass m (computed in closed form):
#   centre of mass at height zc = 2 h k / (5 + k^2) above the meridian's origin (the object frame's
#   origin is the centre of mass, so the surface is shifted down by zc), and about it
#   izz = 2 m r^2 (k^4 + 18 k^2 + 21) / (21 (k^2 + 5)),
#   ixx = iyy = m (9 h^2 k^4 - 18 h^2 k^2 + 105 h^2 + r^2 (k^6 + 23 k^4 + 111 k^2 + 105)) / (21 (k^2 + 5)^2)
#   (k = 0 gives the ellipsoid's m (r^2 + h^2) / 5 and 2 m r^2 / 5).
# The contacts start at the latitude 0.19, near where the surface normal is horizontal
# (rho'(v) = 0 at v = 0.1872); the object's mass is a runtime parameter (params[5]) and its start
# orientation is given as roll-pitch-yaw.
rollgen: 1
space: 3
name: three_finger_egg3d
description: The spatial three-finger hand holding an egg given as a parametric surface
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
  r_egg: 0.033              # radius of the meridian at the equator (k = 0)
  h_egg: 0.042              # half height
  k_egg: 0.2                # egg-ness (0: an ellipsoid of revolution)
  zc: 2*h_egg*k_egg/(5 + k_egg^2)
  m_obj: 0.1
runtime: [m_obj]
mu: 0.6
gravity: [0, 0, -9.81]
control: {kp: 25, kv: 10, grasp_force: 2.0}
internal_force: heuristic
object:
  shape:
    surface:
      x: r_egg*cos(lon)*cos(lat)*(1 + k_egg*sin(lat))
      y: r_egg*sin(lon)*cos(lat)*(1 + k_egg*sin(lat))
      z: h_egg*sin(lat) - zc
      parameters: [lon, lat]
  mass: m_obj
  inertia:
    ixx: m_obj*(9*h_egg^2*k_egg^4 - 18*h_egg^2*k_egg^2 + 105*h_egg^2 + r_egg^2*(k_egg^6 + 23*k_egg^4 + 111*k_egg^2 + 105))/(21*(k_egg^2 + 5)^2)
    iyy: m_obj*(9*h_egg^2*k_egg^4 - 18*h_egg^2*k_egg^2 + 105*h_egg^2 + r_egg^2*(k_egg^6 + 23*k_egg^4 + 111*k_egg^2 + 105))/(21*(k_egg^2 + 5)^2)
    izz: 2*m_obj*r_egg^2*(k_egg^4 + 18*k_egg^2 + 21)/(21*(k_egg^2 + 5))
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
    start: {xi_o: [a0, 0.19], xi_f: [0, 0.92], q: [0, -0.06, 0.98], hold: [u_o, v_o]}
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
    start: {xi_o: [a1, 0.19], xi_f: [0, 0.92], q: [0, -0.06, 0.98], hold: [u_o, v_o]}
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
    start: {xi_o: [a2, 0.19], xi_f: [0, 0.92], q: [0, -0.06, 0.98], hold: [u_o, v_o]}
trajectory:
  x: 0.01*sin(t)
  y: 0.01*(1 - cos(t))
  z: 0.0855 + 0.005*sin(2*t)
  roll: 0.1*sin(2*t)
  pitch: 0.15*sin(t)
  yaw: 0.25*sin(t)
  duration: 2*pi
initial:
  pose: {position: [0, 0, 0.0855], rpy: [0, 0, 0]}
  velocity: {v: [0, 0, 0], omega: [0, 0, 0]}
