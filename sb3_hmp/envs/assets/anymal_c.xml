<!--
  ANYmal C quadruped on flat ground, with primitive collision geometry only (no meshes).

  Authored for sb3_hmp. The kinematic and inertial parameters (link masses, centres of mass, inertia tensors, joint
  positions, axes and ranges, the 80 N m torque limit) are those of ANYbotics' ANYmal C description, published under
  the BSD-3-Clause licence, Copyright (c) 2020 ANYbotics AG; see docs/envs.md. Geometry, contact settings and
  actuator gains are our own choices.

  Conventions: every body frame is aligned with the base frame (x forward, y left, z up) at zero joint angles, so
  the inertias are given as full tensors in that frame. HAA joints turn about +x, HFE and KFE joints about +y.
  The PD gains below are the defaults (legged_gym's kp 80, kd 2); AnymalEnv rewrites them from its arguments.
-->
<mujoco model="anymal_c_primitive">
  <compiler angle="radian" autolimits="true"/>
  <!-- implicitfast treats the actuators' velocity gain implicitly, which keeps kd stable at a 5 ms step.
       With soft pyramidal friction alone, loaded feet creep outwards and the robot slowly does the splits; two
       noslip iterations stop that at a fraction of the cost of an elliptic cone with a high impratio. -->
  <option timestep="0.005" integrator="implicitfast" cone="pyramidal" noslip_iterations="2"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <default class="anymal">
      <!-- Armature stands in for the drives' reflected rotor inertia; damping comes from the actuators' kv. -->
      <joint armature="0.01" damping="0"/>
      <!-- Robot geoms touch the ground only (conaffinity 1 against the floor's contype 1), never each other:
           few contact pairs keep stepping fast. -->
      <geom contype="0" conaffinity="1" condim="3" friction="0.8 0.02 0.01" material="dark"/>
      <position kp="80" kv="2" ctrlrange="-6.28 6.28" forcerange="-80 80"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.40 0.48" rgb2="0.22 0.28 0.34" width="512" height="512"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.95 0.97 1.0" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="shell" rgba="0.80 0.12 0.08 1"/>
    <material name="dark" rgba="0.12 0.12 0.12 1"/>
    <material name="drive" rgba="0.45 0.45 0.48 1"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 5" dir="-0.3 0.2 -1" diffuse="0.6 0.6 0.6"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1" conaffinity="0" condim="3"/>

    <body name="base" pos="0 0 0.56" childclass="anymal">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0 -2.2 0.45" xyaxes="1 0 0 0 0.25 1"/>
      <inertial mass="19.2035" pos="0.0025 0 0.0502" fullinertia="0.21737 0.63956 0.62403 0 0 0"/>
      <geom name="base" type="box" size="0.40 0.13 0.09" material="shell"/>
      <geom class="visual" type="box" size="0.06 0.10 0.07" pos="0.46 0 0" material="dark"/>
      <geom class="visual" type="box" size="0.06 0.10 0.07" pos="-0.46 0 0" material="dark"/>

      <!-- Left front leg -->
      <body name="LF_HIP" pos="0.2999 0.104 0">
        <inertial mass="2.781" pos="0.05666 0.01739 -0.00046"
                  fullinertia="0.0032955 0.0049383 0.0058330 -4.453e-05 -9.791e-05 1.3581e-04"/>
        <joint name="LF_HAA" axis="1 0 0" range="-0.72 0.49"/>
        <geom class="visual" type="cylinder" size="0.06 0.04" pos="0.0599 0.05 0" zaxis="0 1 0" material="drive"/>
        <body name="LF_THIGH" pos="0.0599 0.08381 0">
          <inertial mass="3.071" pos="-0.00005 0.03081 -0.2457"
                    fullinertia="0.029904 0.029564 0.0048611 -4.430e-05 -9.445e-05 4.1425e-03"/>
          <joint name="LF_HFE" axis="0 1 0"/>
          <geom name="LF_THIGH" type="capsule" size="0.04" fromto="0 0.03 0 0 0.03 -0.285"/>
          <body name="LF_SHANK" pos="0 0.1003 -0.285">
            <inertial mass="0.58842" pos="0.06125 0.00546 -0.08066"
                      fullinertia="0.0088104 0.010161 0.0015498 5.357e-05 1.8194e-03 -2.265e-05"/>
            <joint name="LF_KFE" axis="0 1 0"/>
            <geom name="LF_SHANK" type="capsule" size="0.02" fromto="0.02 0 0 0.08795 0.01305 -0.26"/>
            <geom name="LF_FOOT" type="sphere" size="0.03" pos="0.08795 0.01305 -0.31547"/>
          </body>
        </body>
      </body>

      <!-- Right front leg -->
      <body name="RF_HIP" pos="0.2999 -0.104 0">
        <inertial mass="2.781" pos="0.05676 -0.01739 -0.00046"
                  fullinertia="0.0032955 0.0049401 0.0058348 -4.503e-05 1.0000e-04 -1.3581e-04"/>
        <joint name="RF_HAA" axis="1 0 0" range="-0.49 0.72"/>
        <geom class="visual" type="cylinder" size="0.06 0.04" pos="0.0599 -0.05 0" zaxis="0 1 0" material="drive"/>
        <body name="RF_THIGH" pos="0.0599 -0.08381 0">
          <inertial mass="3.071" pos="0.00005 -0.03081 -0.2457"
                    fullinertia="0.029904 0.029564 0.0048611 -4.439e-05 1.1479e-04 -4.1424e-03"/>
          <joint name="RF_HFE" axis="0 1 0"/>
          <geom name="RF_THIGH" type="capsule" size="0.04" fromto="0 -0.03 0 0 -0.03 -0.285"/>
          <body name="RF_SHANK" pos="0 -0.1003 -0.285">
            <inertial mass="0.58842" pos="0.06125 -0.00546 -0.08066"
                      fullinertia="0.0088104 0.010161 0.0015498 -5.357e-05 1.8194e-03 2.265e-05"/>
            <joint name="RF_KFE" axis="0 1 0"/>
            <geom name="RF_SHANK" type="capsule" size="0.02" fromto="0.02 0 0 0.08795 -0.01305 -0.26"/>
            <geom name="RF_FOOT" type="sphere" size="0.03" pos="0.08795 -0.01305 -0.31547"/>
          </body>
        </body>
      </body>

      <!-- Left hind leg -->
      <body name="LH_HIP" pos="-0.2999 0.104 0">
        <inertial mass="2.781" pos="-0.05676 0.01739 -0.00046"
                  fullinertia="0.0032955 0.0049401 0.0058348 -4.503e-05 -1.0000e-04 1.3581e-04"/>
        <joint name="LH_HAA" axis="1 0 0" range="-0.72 0.49"/>
        <geom class="visual" type="cylinder" size="0.06 0.04" pos="-0.0599 0.05 0" zaxis="0 1 0" material="drive"/>
        <body name="LH_THIGH" pos="-0.0599 0.08381 0">
          <inertial mass="3.071" pos="0.00005 0.03081 -0.2457"
                    fullinertia="0.029904 0.029564 0.0048611 -4.439e-05 -1.1479e-04 4.1424e-03"/>
          <joint name="LH_HFE" axis="0 1 0"/>
          <geom name="LH_THIGH" type="capsule" size="0.04" fromto="0 0.03 0 0 0.03 -0.285"/>
          <body name="LH_SHANK" pos="0 0.1003 -0.285">
            <inertial mass="0.58842" pos="-0.06125 0.00546 -0.08066"
                      fullinertia="0.0088104 0.010161 0.0015498 -5.357e-05 -1.8194e-03 -2.265e-05"/>
            <joint name="LH_KFE" axis="0 1 0"/>
            <geom name="LH_SHANK" type="capsule" size="0.02" fromto="-0.02 0 0 -0.08795 0.01305 -0.26"/>
            <geom name="LH_FOOT" type="sphere" size="0.03" pos="-0.08795 0.01305 -0.31547"/>
          </body>
        </body>
      </body>

      <!-- Right hind leg -->
      <body name="RH_HIP" pos="-0.2999 -0.104 0">
        <inertial mass="2.781" pos="-0.05666 -0.01739 -0.00046"
                  fullinertia="0.0032955 0.0049383 0.0058330 -4.453e-05 9.791e-05 -1.3581e-04"/>
        <joint name="RH_HAA" axis="1 0 0" range="-0.49 0.72"/>
        <geom class="visual" type="cylinder" size="0.06 0.04" pos="-0.0599 -0.05 0" zaxis="0 1 0" material="drive"/>
        <body name="RH_THIGH" pos="-0.0599 -0.08381 0">
          <inertial mass="3.071" pos="-0.00005 -0.03081 -0.2457"
                    fullinertia="0.029904 0.029564 0.0048611 -4.430e-05 9.445e-05 -4.1425e-03"/>
          <joint name="RH_HFE" axis="0 1 0"/>
          <geom name="RH_THIGH" type="capsule" size="0.04" fromto="0 -0.03 0 0 -0.03 -0.285"/>
          <body name="RH_SHANK" pos="0 -0.1003 -0.285">
            <inertial mass="0.58842" pos="-0.06125 -0.00546 -0.08066"
                      fullinertia="0.0088104 0.010161 0.0015498 5.357e-05 -1.8194e-03 2.265e-05"/>
            <joint name="RH_KFE" axis="0 1 0"/>
            <geom name="RH_SHANK" type="capsule" size="0.02" fromto="-0.02 0 0 -0.08795 -0.01305 -0.26"/>
            <geom name="RH_FOOT" type="sphere" size="0.03" pos="-0.08795 -0.01305 -0.31547"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position class="anymal" name="LF_HAA" joint="LF_HAA"/>
    <position class="anymal" name="LF_HFE" joint="LF_HFE"/>
    <position class="anymal" name="LF_KFE" joint="LF_KFE"/>
    <position class="anymal" name="RF_HAA" joint="RF_HAA"/>
    <position class="anymal" name="RF_HFE" joint="RF_HFE"/>
    <position class="anymal" name="RF_KFE" joint="RF_KFE"/>
    <position class="anymal" name="LH_HAA" joint="LH_HAA"/>
    <position class="anymal" name="LH_HFE" joint="LH_HFE"/>
    <position class="anymal" name="LH_KFE" joint="LH_KFE"/>
    <position class="anymal" name="RH_HAA" joint="RH_HAA"/>
    <position class="anymal" name="RH_HFE" joint="RH_HFE"/>
    <position class="anymal" name="RH_KFE" joint="RH_KFE"/>
  </actuator>

  <keyframe>
    <!-- legged_gym's default joint angles, feet just above the ground (they touch at a base height of 0.549 m). -->
    <key name="stand"
         qpos="0 0 0.56 1 0 0 0  0 0.4 -0.8  0 0.4 -0.8  0 -0.4 0.8  0 -0.4 0.8"
         ctrl="0 0.4 -0.8  0 0.4 -0.8  0 -0.4 0.8  0 -0.4 0.8"/>
  </keyframe>
</mujoco>
