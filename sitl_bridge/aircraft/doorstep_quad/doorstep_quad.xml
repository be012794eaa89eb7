<?xml version="1.0"?>
<!--
  Doorstep quadcopter: a 1.5 kg, 450 mm (motor to motor, diagonal) X quadcopter for the SITL bridge.

  Frames (JSBSim): structural X aft, Y right, Z up, metres here; body X forward, Y right, Z down.
  The CG is the structural origin. Motors are numbered as PX4's quad X (engine index = motor - 1):
    engine 0: front right, CCW   engine 1: rear left, CCW
    engine 2: front left,  CW    engine 3: rear right, CW
  Each motor is a JSBSim brushless_dc_motor driving a fixed-pitch propeller whose axis points up
  (orient pitch 90 deg); the ESC command is fcs/throttle-cmd-norm[i] in [0, 1] (battery voltage fraction).
  With the axis up, JSBSim's sense +1 is a propeller turning counter-clockwise seen from above: its
  reaction torque yaws the body clockwise (nose right), as PX4's CCW motors 1 and 2 do.
  The flight controller (attitude / rates / mixer) lives in sitl_bridge/jsbsim_dynamics.py.

  Design point (sea level, 1.225 kg/m^3): hover at about 3.68 N per motor (throttle ~0.63); normalised
  thrust 1.0 = 7.36 N per motor = 2 x weight in total (PX4's MPC_THR_HOVER = 0.5) at throttle ~0.90.

  Aerodynamics: rotor drag (linear in the in-plane airspeed, 0.15 N per m/s, i.e. 0.1 1/s for 1.5 kg)
  plus a small quadratic body drag (CdA 0.012 m^2 sideways, 0.03 m^2 vertically), and light rotational
  damping. No lift: the vehicle flies on its rotors only.
  The feet are four skid contacts at the CG height, so that the reported altitude is 0 on the ground.
-->
<fdm_config name="doorstep_quad" version="2.0" release="BETA">
  <fileheader>
    <author>Doorstep project</author>
    <description>1.5 kg X quadcopter, four BLDC motors with 10 in propellers</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.05 </wingarea>
    <wingspan unit="M"> 0.45 </wingspan>
    <chord unit="M"> 0.2 </chord>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.021 </ixx>
    <iyy unit="KG*M2"> 0.021 </iyy>
    <izz unit="KG*M2"> 0.037 </izz>
    <ixy unit="KG*M2"> 0 </ixy>
    <ixz unit="KG*M2"> 0 </ixz>
    <iyz unit="KG*M2"> 0 </iyz>
    <emptywt unit="KG"> 1.5 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <contact type="BOGEY" name="FOOT_FRONT_RIGHT">
      <location unit="M"> <x> -0.12 </x> <y> 0.12 </y> <z> 0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="N/M"> 1500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 45 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_FRONT_LEFT">
      <location unit="M"> <x> -0.12 </x> <y> -0.12 </y> <z> 0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="N/M"> 1500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 45 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_REAR_LEFT">
      <location unit="M"> <x> 0.12 </x> <y> -0.12 </y> <z> 0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="N/M"> 1500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 45 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_REAR_RIGHT">
      <location unit="M"> <x> 0.12 </x> <y> 0.12 </y> <z> 0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="N/M"> 1500 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 45 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="doorstep_bldc_560kv" name="motor1 front right">
      <thruster file="doorstep_prop_10x4p5">
        <location unit="M"> <x> -0.159 </x> <y> 0.159 </y> <z> 0.03 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 90 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1.0 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
    <engine file="doorstep_bldc_560kv" name="motor2 rear left">
      <thruster file="doorstep_prop_10x4p5">
        <location unit="M"> <x> 0.159 </x> <y> -0.159 </y> <z> 0.03 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 90 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1.0 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
    <engine file="doorstep_bldc_560kv" name="motor3 front left">
      <thruster file="doorstep_prop_10x4p5">
        <location unit="M"> <x> -0.159 </x> <y> -0.159 </y> <z> 0.03 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 90 </pitch> <yaw> 0 </yaw> </orient>
        <sense> -1.0 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
    <engine file="doorstep_bldc_560kv" name="motor4 rear right">
      <thruster file="doorstep_prop_10x4p5">
        <location unit="M"> <x> 0.159 </x> <y> 0.159 </y> <z> 0.03 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 90 </pitch> <yaw> 0 </yaw> </orient>
        <sense> -1.0 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <aerodynamics>
    <!-- Body axes, forces in lbf. Linear rotor drag: 0.15 N/(m/s) = 0.0102783 lbf/(ft/s).
         Quadratic drag: 0.5 rho CdA |v| v with rho in slug/ft^3 and CdA in ft^2. -->
    <axis name="X">
      <function name="aero/force/x-drag-lbs">
        <description>rotor drag and body drag along body x</description>
        <sum>
          <product>
            <value> -0.0102783 </value>
            <property> velocities/u-aero-fps </property>
          </product>
          <product>
            <value> -0.0645834 </value> <!-- 0.5 * 0.012 m^2 in ft^2 -->
            <property> atmosphere/rho-slugs_ft3 </property>
            <property> velocities/u-aero-fps </property>
            <abs> <property> velocities/u-aero-fps </property> </abs>
          </product>
        </sum>
      </function>
    </axis>
    <axis name="Y">
      <function name="aero/force/y-drag-lbs">
        <description>rotor drag and body drag along body y</description>
        <sum>
          <product>
            <value> -0.0102783 </value>
            <property> velocities/v-aero-fps </property>
          </product>
          <product>
            <value> -0.0645834 </value>
            <property> atmosphere/rho-slugs_ft3 </property>
            <property> velocities/v-aero-fps </property>
            <abs> <property> velocities/v-aero-fps </property> </abs>
          </product>
        </sum>
      </function>
    </axis>
    <axis name="Z">
      <function name="aero/force/z-drag-lbs">
        <description>drag along body z (the climb/sink drag of the frame; the rotors' own loss of
          thrust in a climb is in the propeller's CT(J))</description>
        <sum>
          <product>
            <value> -0.0102783 </value>
            <property> velocities/w-aero-fps </property>
          </product>
          <product>
            <value> -0.1614585 </value> <!-- 0.5 * 0.03 m^2 in ft^2 -->
            <property> atmosphere/rho-slugs_ft3 </property>
            <property> velocities/w-aero-fps </property>
            <abs> <property> velocities/w-aero-fps </property> </abs>
          </product>
        </sum>
      </function>
    </axis>
    <!-- Rotational damping, 0.004 N m per rad/s on roll and pitch, 0.002 on yaw (in lbf ft). -->
    <axis name="ROLL">
      <function name="aero/moment/roll-damping-lbsft">
        <product> <value> -0.00295 </value> <property> velocities/p-aero-rad_sec </property> </product>
      </function>
    </axis>
    <axis name="PITCH">
      <function name="aero/moment/pitch-damping-lbsft">
        <product> <value> -0.00295 </value> <property> velocities/q-aero-rad_sec </property> </product>
      </function>
    </axis>
    <axis name="YAW">
      <function name="aero/moment/yaw-damping-lbsft">
        <product> <value> -0.001475 </value> <property> velocities/r-aero-rad_sec </property> </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
