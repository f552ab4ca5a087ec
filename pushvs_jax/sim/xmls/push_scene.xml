<!--
  The pushing scene of pushvs_jax's MJX plant (see docs/mjx_plant.md).

  World z up, floor z = 0.  The box's body x is its width, body y its depth.
  A robot's heading is its hinge angle h, measured like the object's theta:
  it drives along its body +y = (-sin h, cos h).

  Contacts: every geom has contype = conaffinity = 0, so only the declared
  <pair>s below exist: floor-box (plane-box, up to 4 corner contacts in MJX)
  and bumper-box for each robot (sphere-box, one point contact).  The robots
  have no z joint, so they need no floor contact.

  object.polygon: mjx_plant.add_prism makes box_geom a convex mesh of the prism
  (same pairs: plane-mesh, up to 4 of its bottom vertices, and sphere-mesh).

  Floor friction: the floor-box pair is frictionless (condim 1): it carries the
  box's weight only.  mjx_plant.step applies the Coulomb floor friction itself,
  mu_f N_i at each of MJX's support points with MJX's normal forces N_i
  (regularized below a slip speed eps ~ 2 mu_f g dt).  Reason: MuJoCo's soft
  frictional contacts push a sliding box off the floor at about mu |v_slip|
  (the convex contact model's known separation effect), so the box hops and
  the stiff pushers chatter against it; see docs/mjx_plant.md.
  mu_f is stored in the box geom's friction[0]; mu_c in the bumper pairs.

  Drive: each robot has world slide x, world slide y and hinge z joints, each
  with a velocity servo: a general actuator with force B (ctrl - qvel)
  (gainprm B, biasprm 0 0 -B).  The servo is explicit, so the contact solver
  sees exactly the force it will get (joint damping, which Euler integrates
  implicitly, is invisible to the solver: it made the pushers kick the box).
  The robots are heavy (500 kg, 50 kg m^2) and dt B / M = 1: the servo is
  deadbeat, a target velocity is reached in one step, and the heavy robot is
  a velocity source for the 10 kg box.  mjx_plant.step computes ctrl each
  substep from (v, heading): world velocity v (-sin h, cos h) and turn rate
  omega, so the lateral velocity is servoed to zero.  The motors' ctrlrange
  holds the per-rollout limits: +-max_speed on the slides (never binding:
  |v| <= max_speed is clipped first), +-max_turn on the hinges.
-->
<mujoco model="push_scene">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
  <option timestep="0.005" integrator="Euler" solver="Newton" iterations="4" ls_iterations="8"
          cone="pyramidal" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="servo_lin">
      <joint type="slide" damping="0" armature="0" limited="false"/>
    </default>
    <default class="servo_rot">
      <joint type="hinge" axis="0 0 1" damping="0" armature="0" limited="false"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>

    <body name="box" pos="0 0 0.25">
      <freejoint name="box_free"/>
      <!-- friction[0] is mu_f, the box-floor Coulomb coefficient that mjx_plant.step applies -->
      <geom name="box_geom" type="box" size="0.5 0.4 0.25" mass="10" friction="0.5 0.005 0.0001" rgba="0.8 0.5 0.2 1"/>
    </body>

    <body name="robot0" pos="0 0 0">
      <inertial pos="0 0 0" mass="500" diaginertia="50 50 50"/>
      <joint name="robot0_x" class="servo_lin" axis="1 0 0"/>
      <joint name="robot0_y" class="servo_lin" axis="0 1 0"/>
      <joint name="robot0_h" class="servo_rot"/>
      <geom name="robot0_body" type="cylinder" size="0.12 0.05" pos="0 0 0.06" mass="0" rgba="0.2 0.3 0.8 1"/>
      <geom name="robot0_bumper" type="sphere" size="0.03" pos="0 0.12 0.05" mass="0" rgba="0.1 0.1 0.1 1"/>
    </body>

    <body name="robot1" pos="0 0 0">
      <inertial pos="0 0 0" mass="500" diaginertia="50 50 50"/>
      <joint name="robot1_x" class="servo_lin" axis="1 0 0"/>
      <joint name="robot1_y" class="servo_lin" axis="0 1 0"/>
      <joint name="robot1_h" class="servo_rot"/>
      <geom name="robot1_body" type="cylinder" size="0.12 0.05" pos="0 0 0.06" mass="0" rgba="0.2 0.8 0.3 1"/>
      <geom name="robot1_bumper" type="sphere" size="0.03" pos="0 0.12 0.05" mass="0" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>

  <contact>
    <pair name="floor_box" geom1="floor" geom2="box_geom" condim="1" friction="1e-9 1e-9 0 0 0"
          solref="0.01 1" solimp="0.95 0.99 0.001 0.5 2"/>
    <pair name="bumper0_box" geom1="robot0_bumper" geom2="box_geom" condim="3" friction="0.6 0.6 0.005 0.0001 0.0001"
          solref="0.01 1" solimp="0.95 0.99 0.001 0.5 2"/>
    <pair name="bumper1_box" geom1="robot1_bumper" geom2="box_geom" condim="3" friction="0.6 0.6 0.005 0.0001 0.0001"
          solref="0.01 1" solimp="0.95 0.99 0.001 0.5 2"/>
  </contact>

  <actuator>
    <general name="robot0_vx" joint="robot0_x" gainprm="100000" biastype="affine" biasprm="0 0 -100000" ctrlrange="-0.5 0.5"/>
    <general name="robot0_vy" joint="robot0_y" gainprm="100000" biastype="affine" biasprm="0 0 -100000" ctrlrange="-0.5 0.5"/>
    <general name="robot0_w" joint="robot0_h" gainprm="10000" biastype="affine" biasprm="0 0 -10000" ctrlrange="-1.5 1.5"/>
    <general name="robot1_vx" joint="robot1_x" gainprm="100000" biastype="affine" biasprm="0 0 -100000" ctrlrange="-0.5 0.5"/>
    <general name="robot1_vy" joint="robot1_y" gainprm="100000" biastype="affine" biasprm="0 0 -100000" ctrlrange="-0.5 0.5"/>
    <general name="robot1_w" joint="robot1_h" gainprm="10000" biastype="affine" biasprm="0 0 -10000" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
