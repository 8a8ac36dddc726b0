<!--
  Pololu m3pi (3pi robot base + m3pi expansion board + mbed), as one MuJoCo body tree.

  This file is the ONE source of truth for the robot's dimensions: the controller, the
  scene builder and the hardware loop read wheel radius, track width, chassis radius and
  motor limits from here (controllers/robot_spec.py parses it without MuJoCo).

  Figures and where they come from
  - Chassis diameter 95 mm (radius 0.0475 m): Pololu 3pi user's guide ("9.5 cm").
  - Wheels: 32 mm diameter (radius 0.016 m): Pololu 3pi user's guide.
  - Track width (wheel centre to wheel centre) 0.090 m: UNVERIFIED, Pololu does not publish
    it; the wheels sit inside the 9.5 cm disc, about 9 cm apart.
  - Motors: 30:1 micro metal gearmotors, about 700 rpm free-running (Pololu 3pi guide),
    i.e. 700 * 2 pi / 60 = 73.3 rad/s at the wheel = 1.17 m/s wheel surface speed
    (a forum report gives "about 1 m/s at full PWM" under load). The velocity servos are
    limited to +/- 73.3 rad/s (ctrlrange).
  - Motor torque limit 0.04 N m per wheel at the wheel: UNVERIFIED (order of the 30:1
    gearmotor's stall torque at the 3pi's regulated motor voltage).
  - Mass 0.282 kg in all: chassis with 4 AAA cells, m3pi board and mbed 0.270 kg,
    wheels 0.006 kg each: UNVERIFIED (reference range 0.25 to 0.3 kg).
  - Two ball casters (front and back), modelled as frictionless spheres (condim 1): the
    low-friction ball of the real caster rolls freely in every direction. They sit 1 mm
    above the floor when the robot is level, so the wheels carry the weight and a caster
    only takes load when the chassis pitches (with all four touching, the soft contacts
    share the weight and the wheels slip: 20-35% speed loss measured).

  Modelling choices (for speed and correct rolling)
  - The wheel's collision shape is a sphere of the wheel radius: one contact point under
    the axle, exactly the rolling-wheel kinematics (v = omega * r); a cylinder is drawn.
  - Contact filtering: wheels and casters touch only the floor (contype 0,
    conaffinity 1); chassis touch chassis and walls (contype 2, conaffinity 2). Floor
    geoms use contype 1, conaffinity 0; wall geoms contype 2, conaffinity 0.
  - The body frame origin is the axle midpoint; x points forward, y to the left.
-->
<mujoco model="m3pi">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="0" numslices="12" numstacks="4" numquads="1"/>
  </visual>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.8 0.8 1"
          contype="1" conaffinity="0" friction="1 0.005 0.0001"/>

    <body name="m3pi" pos="0 0 0.016">
      <freejoint name="root"/>
      <!-- 3pi base, m3pi board and mbed: one rigid chassis (collision) plus drawn layers -->
      <geom name="chassis" type="cylinder" size="0.0475 0.02" pos="0 0 0.01" mass="0.27"
            contype="2" conaffinity="2" condim="3" friction="0.3 0.005 0.0001"
            rgba="0.15 0.15 0.15 1"/>
      <geom name="board" type="cylinder" size="0.045 0.003" pos="0 0 0.033" mass="0"
            contype="0" conaffinity="0" rgba="0.1 0.45 0.15 1"/>
      <geom name="heading" type="box" size="0.018 0.006 0.004" pos="0.022 0 0.037" mass="0"
            contype="0" conaffinity="0" rgba="1 0.85 0.1 1"/>
      <geom name="caster_front" type="sphere" size="0.005" pos="0.035 0 -0.010" mass="0"
            contype="0" conaffinity="1" condim="1" rgba="0.6 0.6 0.6 1"/>
      <geom name="caster_back" type="sphere" size="0.005" pos="-0.035 0 -0.010" mass="0"
            contype="0" conaffinity="1" condim="1" rgba="0.6 0.6 0.6 1"/>

      <body name="left_wheel" pos="0 0.045 0">
        <joint name="left_wheel" type="hinge" axis="0 1 0" damping="1e-5" armature="2e-6"/>
        <geom name="left_wheel" type="sphere" size="0.016" mass="0.006" group="3"
              contype="0" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
        <geom name="left_tyre" type="cylinder" size="0.016 0.0035" euler="1.5707963 0 0"
              mass="0" contype="0" conaffinity="0" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.045 0">
        <joint name="right_wheel" type="hinge" axis="0 1 0" damping="1e-5" armature="2e-6"/>
        <geom name="right_wheel" type="sphere" size="0.016" mass="0.006" group="3"
              contype="0" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
        <geom name="right_tyre" type="cylinder" size="0.016 0.0035" euler="1.5707963 0 0"
              mass="0" contype="0" conaffinity="0" rgba="0.05 0.05 0.05 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- velocity servos: torque = kv (ctrl - wheel speed), within the motor's torque and speed -->
    <velocity name="left_motor" joint="left_wheel" kv="0.01" ctrlrange="-73.3 73.3"
              forcerange="-0.04 0.04"/>
    <velocity name="right_motor" joint="right_wheel" kv="0.01" ctrlrange="-73.3 73.3"
              forcerange="-0.04 0.04"/>
  </actuator>
</mujoco>
