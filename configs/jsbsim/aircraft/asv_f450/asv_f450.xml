<?xml version="1.0"?>
<!--
  asv_f450: the vehicle model asv sim flies (sim_autopilot/dynamics.py).

  Derived from the F450 quadrotor bundled with the jsbsim package (same mass, inertia, rotor layout,
  DJI E305 motors and DJI 9450 propellers, which are loaded from the package's engine directory), with
  three changes for asv:
    * no flight-control / effector / sensor systems: asv's own cascaded controllers write
      fcs/throttle-cmd-norm[0..3] directly (the mixer lives in sim_autopilot/control.py);
    * no aerodynamics tables: body drag and wind are applied by sim_autopilot/dynamics.py as an
      explicit force (the bundled tables model a tiny wing of 0.016 m^2 that does not matter here);
    * external_reactions: three forces at the CG along local North, East, Down through which
      asv applies contact (spring-damper + friction), drag and wind forces, and three moments about
      the CG in body axes through which the torque of a contact at the probe tip enters.
  Rotor order (engine index): 0 front-right (CCW thrust sense +1), 1 aft-left (+1), 2 front-left (-1),
  3 aft-right (-1). JSBSim structural frame: x aft, y right, z up.
-->
<fdm_config name="asv_f450" version="2.0" release="BETA">
  <fileheader>
    <author>asv project</author>
    <description>F450-class quadrotor for asv sim (derived from the jsbsim F450)</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2">0.016129</wingarea>
    <wingspan unit="M">0.127</wingspan>
    <chord unit="M">0.127</chord>
    <location name="AERORP" unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
    <location name="EYEPOINT" unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
    <location name="VRP" unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
  </metrics>

  <mass_balance>
    <emptywt unit="KG">1.4</emptywt>
    <location name="CG" unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
    <ixx unit="KG*M2">0.0190</ixx>
    <iyy unit="KG*M2">0.0190</iyy>
    <izz unit="KG*M2">0.0252</izz>
    <ixy unit="KG*M2">0.0</ixy>
    <ixz unit="KG*M2">0.0</ixz>
    <iyz unit="KG*M2">0.0</iyz>
  </mass_balance>

  <ground_reactions>
    <!-- four skid points under the arms (the bundled model uses three) -->
    <contact name="front_right" type="BOGEY">
      <location unit="M"><x>-0.1016</x><y>0.1016</y><z>-0.1524</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <rolling_friction>0.02</rolling_friction>
      <spring_coeff unit="N/M">2500</spring_coeff><damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
    <contact name="front_left" type="BOGEY">
      <location unit="M"><x>-0.1016</x><y>-0.1016</y><z>-0.1524</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <rolling_friction>0.02</rolling_friction>
      <spring_coeff unit="N/M">2500</spring_coeff><damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
    <contact name="aft_left" type="BOGEY">
      <location unit="M"><x>0.1016</x><y>-0.1016</y><z>-0.1524</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <rolling_friction>0.02</rolling_friction>
      <spring_coeff unit="N/M">2500</spring_coeff><damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
    <contact name="aft_right" type="BOGEY">
      <location unit="M"><x>0.1016</x><y>0.1016</y><z>-0.1524</z></location>
      <static_friction>0.8</static_friction><dynamic_friction>0.5</dynamic_friction>
      <rolling_friction>0.02</rolling_friction>
      <spring_coeff unit="N/M">2500</spring_coeff><damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="DJI_E305" name="front right">
      <thruster file="DJI_9450">
        <location unit="M"><x>-0.1651</x><y>0.1651</y><z>0.025</z></location>
        <orient unit="DEG"><roll>0</roll><pitch>90</pitch><yaw>0</yaw></orient>
        <sense>1.0</sense><p_factor>0.0</p_factor>
      </thruster>
    </engine>
    <engine file="DJI_E305" name="aft left">
      <thruster file="DJI_9450">
        <location unit="M"><x>0.1651</x><y>-0.1651</y><z>0.025</z></location>
        <orient unit="DEG"><roll>0</roll><pitch>90</pitch><yaw>0</yaw></orient>
        <sense>1.0</sense><p_factor>0.0</p_factor>
      </thruster>
    </engine>
    <engine file="DJI_E305" name="front left">
      <thruster file="DJI_9450">
        <location unit="M"><x>-0.1651</x><y>-0.1651</y><z>0.025</z></location>
        <orient unit="DEG"><roll>0</roll><pitch>90</pitch><yaw>0</yaw></orient>
        <sense>-1.0</sense><p_factor>0.0</p_factor>
      </thruster>
    </engine>
    <engine file="DJI_E305" name="aft right">
      <thruster file="DJI_9450">
        <location unit="M"><x>0.1651</x><y>0.1651</y><z>0.025</z></location>
        <orient unit="DEG"><roll>0</roll><pitch>90</pitch><yaw>0</yaw></orient>
        <sense>-1.0</sense><p_factor>0.0</p_factor>
      </thruster>
    </engine>
  </propulsion>

  <aerodynamics>
    <!-- JSBSim needs an aerodynamics element; drag is applied through external_reactions instead -->
    <axis name="DRAG">
      <function name="aero/force/asv_drag_none">
        <description>no tabulated drag (see dynamics.py)</description>
        <value>0.0</value>
      </function>
    </axis>
    <axis name="ROLL">
      <function name="aero/moment/asv_roll_none">
        <description>no tabulated moments</description>
        <value>0.0</value>
      </function>
    </axis>
  </aerodynamics>

  <external_reactions>
    <force name="asv_north" frame="LOCAL">
      <location unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
      <direction><x>1.0</x><y>0.0</y><z>0.0</z></direction>
    </force>
    <force name="asv_east" frame="LOCAL">
      <location unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
      <direction><x>0.0</x><y>1.0</y><z>0.0</z></direction>
    </force>
    <force name="asv_down" frame="LOCAL">
      <location unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
      <direction><x>0.0</x><y>0.0</y><z>1.0</z></direction>
    </force>
    <!-- torques about the CG in body axes (x forward, y right, z down): contact at the probe tip -->
    <moment name="asv_roll" frame="BODY">
      <direction><x>1.0</x><y>0.0</y><z>0.0</z></direction>
    </moment>
    <moment name="asv_pitch" frame="BODY">
      <direction><x>0.0</x><y>1.0</y><z>0.0</z></direction>
    </moment>
    <moment name="asv_yaw" frame="BODY">
      <direction><x>0.0</x><y>0.0</y><z>1.0</z></direction>
    </moment>
  </external_reactions>
</fdm_config>
