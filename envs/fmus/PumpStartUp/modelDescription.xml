<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="PumpStartUp"
  guid="{6f1b3c52-2d0e-4f7a-9a51-b10a0c7e0002}"
  description="Start-up of a pump-turbine from standstill to synchronized pumping at the target flow (lab scale; see readme.md)"
  generationTool="pumpturbine-drl (hand-written source FMU)"
  version="1.0"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="PumpStartUp"
    canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2_cosimulation.c"/>
      <File name="fmu_core.c"/>
      <File name="solver.c"/>
      <File name="air_cushion.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg/s"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
    <Unit name="kg/m3"><BaseUnit kg="1" m="-3"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="J/(kg.K)"><BaseUnit m="2" s="-2" K="-1"/></Unit>
    <Unit name="K"><BaseUnit K="1"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="m3"><BaseUnit m="3"/></Unit>
    <Unit name="m3/(s.Pa)"><BaseUnit m="4" s="1" kg="-1"/></Unit>
    <Unit name="kg/(s.Pa)"><BaseUnit m="1" s="1"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad/s"><BaseUnit s="-1" rad="1"/></Unit>
    <Unit name="rpm"><BaseUnit s="-1" rad="1" factor="0.10471975511965977"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m.s"><BaseUnit kg="1" m="2" s="-1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="W"><BaseUnit kg="1" m="2" s="-3"/></Unit>
    <Unit name="s2/m5"><BaseUnit m="-5" s="2"/></Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="150" stepSize="0.2"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"
      description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="air_valve_cmd" valueReference="1" causality="input" variability="continuous"
      description="Air valve command: 0 closed, 1 open (values in between throttle the valve)">
      <Real min="0.0" max="1.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="guide_vane_cmd" valueReference="2" causality="input" variability="continuous"
      description="Guide vane command: -1 close, 0 hold, +1 open at v_gv (values in between move proportionally slower)">
      <Real min="-1.0" max="1.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="speed_switch_cmd" valueReference="3" causality="input" variability="continuous"
      description="Speed switch: 1 (>= 0.5) runs the static frequency converter, 0 switches it off (the unit coasts); no effect once synchronized">
      <Real min="0.0" max="1.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="ball_valve_cmd" valueReference="4" causality="input" variability="continuous"
      description="Ball valve command: 1 (>= 0.5) opens, 0 closes the valve at the speed 1/T_bv">
      <Real min="0.0" max="1.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="ball_valve_position" valueReference="5" causality="output" variability="continuous" initial="calculated"
      description="Ball valve position s: 0 closed, 1 open (Table 6.1: ball valve position)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="rotational_speed" valueReference="6" causality="output" variability="continuous" initial="calculated"
      description="Rotational speed of the runner, in rpm (Table 6.1); range for the default n_s">
      <Real unit="rpm" min="0.0" max="1650.0"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="torque" valueReference="7" causality="output" variability="continuous" initial="calculated"
      description="Hydraulic load torque T_h on the runner (Table 6.1: torque); the physical value, also after synchronization">
      <Real unit="N.m" min="0.0" max="300.0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="synced" valueReference="8" causality="output" variability="discrete" initial="calculated"
      description="1 once the unit is synchronized with the grid (latched)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="flow_rate" valueReference="9" causality="output" variability="continuous" initial="calculated"
      description="Flow rate Q in the pipe, positive when pumping, negative for reverse flow">
      <Real unit="m3/s" min="-0.2" max="0.2"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="flow_rate_target" valueReference="10" causality="output" variability="discrete" initial="calculated"
      description="1 while |Q - Q_target| &lt;= flow_tolerance Q_target (Table 6.1: flow rate target)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="guide_vane_opening" valueReference="11" causality="output" variability="continuous" initial="calculated"
      description="Guide vane opening a (range for the default a_max)">
      <Real unit="m" min="0.0" max="0.02"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="level_switch_max" valueReference="12" causality="output" variability="discrete" initial="calculated"
      description="Water level switch max: 1 when the runner counts as blown out, w &lt;= level_max_ratio w_max">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="air_mass_flow" valueReference="13" causality="output" variability="continuous" initial="calculated"
      description="Air mass flow through the air valve into the cushion (Table 6.1: air mass, per second)">
      <Real unit="kg/s" min="0.0" max="0.002"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="air_valve_position" valueReference="14" causality="output" variability="continuous" initial="calculated"
      description="Air valve stroke position y">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="simulation_time" valueReference="15" causality="output" variability="continuous" initial="calculated"
      description="Simulation time as an output (Table 6.1: time)">
      <Real unit="s" min="0.0" max="150.0"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="level_switch_min" valueReference="16" causality="output" variability="discrete" initial="calculated"
      description="Water level switch min: 1 when w &lt; level_min_ratio w_max (too much air: shutdown)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="air_mass_total" valueReference="17" causality="output" variability="continuous" initial="calculated"
      description="Total air mass blown in since the start (Table 6.1: air volume)">
      <Real unit="kg" min="0.0" max="0.15"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="max_pressure" valueReference="18" causality="output" variability="discrete" initial="calculated"
      description="Max-pressure trip: 1 once the head has stayed above H_trip for t_trip (latched; shutdown)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="air_valve_switch" valueReference="19" causality="output" variability="discrete" initial="calculated"
      description="1 when the air valve command of the last step differs from the one before (commands thresholded at 0.5)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="head" valueReference="20" causality="output" variability="continuous" initial="calculated"
      description="Spiral-case head (Table 6.1: height): the pump head while the guide vanes are open, H_st while they are closed">
      <Real unit="m" min="0.0" max="50.0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="episode_done" valueReference="21" causality="output" variability="discrete" initial="calculated"
      description="1 once the flow has been at the target for t_done in a row while synchronized with the ball valve fully open (latched)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="ball_valve_switch" valueReference="22" causality="output" variability="discrete" initial="calculated"
      description="1 when the ball valve command of the last step differs from the one before (thresholded at 0.5)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="guide_vane_action" valueReference="23" causality="output" variability="discrete" initial="calculated"
      description="1 when the guide vane command of the last step was not 0">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="water_level" valueReference="24" causality="output" variability="continuous" initial="calculated"
      description="Water level w in the draft-tube cone above the cone lip (range for the default w_max)">
      <Real unit="m" min="0.0" max="0.5"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="runner_fill" valueReference="25" causality="output" variability="continuous" initial="calculated"
      description="Runner fill fraction phi: 0 runner in air, 1 watered">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="cushion_pressure" valueReference="26" causality="output" variability="continuous" initial="calculated"
      description="Absolute air cushion pressure p_c">
      <Real unit="Pa" min="0.0" max="300000.0"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="vessel_pressure" valueReference="27" causality="output" variability="continuous" initial="calculated"
      description="Absolute air vessel pressure p_v">
      <Real unit="Pa" min="0.0" max="2000000.0"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="motor_torque" valueReference="28" causality="output" variability="continuous" initial="calculated"
      description="Drive torque T_m: the static frequency converter before synchronization, the grid (= torque) after">
      <Real unit="N.m" min="0.0" max="300.0"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="reverse_flow" valueReference="29" causality="output" variability="discrete" initial="calculated"
      description="1 when the flow ran backwards (Q &lt; -reverse_flow_min) during the last step: water entered a blown-out runner and destroys the cushion">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="flow_target_time" valueReference="30" causality="output" variability="continuous" initial="calculated"
      description="Time in a row at the target flow while synchronized with the ball valve fully open">
      <Real unit="s" min="0.0" max="150.0"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="air_mass_flow_vent" valueReference="31" causality="output" variability="continuous" initial="calculated"
      description="Air mass flow out through the priming vent">
      <Real unit="kg/s" min="0.0" max="0.01"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="P_r" valueReference="32" causality="calculatedParameter" variability="fixed" initial="calculated"
      description="Rated hydraulic input power rho g Q_r H_r / eta_r">
      <Real unit="W"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="rho_water" valueReference="33" causality="parameter" variability="fixed"
      description="Water density">
      <Real unit="kg/m3" min="1.0" max="2000.0" start="998.0"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="g" valueReference="34" causality="parameter" variability="fixed"
      description="Gravitational acceleration">
      <Real unit="m/s2" min="0.1" max="100.0" start="9.81"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="R_air" valueReference="35" causality="parameter" variability="fixed"
      description="Specific gas constant of air">
      <Real unit="J/(kg.K)" min="1.0" max="10000.0" start="287.05"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="T_air" valueReference="36" causality="parameter" variability="fixed"
      description="Air temperature (isothermal cushion and vessel)">
      <Real unit="K" min="1.0" max="1000.0" start="293.15"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="T_ref" valueReference="37" causality="parameter" variability="fixed"
      description="ISO 6358 reference temperature">
      <Real unit="K" min="1.0" max="1000.0" start="293.15"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="rho_ref" valueReference="38" causality="parameter" variability="fixed"
      description="ISO 6358 reference air density">
      <Real unit="kg/m3" min="0.01" max="100.0" start="1.185"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="p_atm" valueReference="39" causality="parameter" variability="fixed"
      description="Atmospheric pressure on the vented tailwater">
      <Real unit="Pa" min="1000.0" max="1000000.0" start="101300.0"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="w_max" valueReference="40" causality="parameter" variability="fixed"
      description="Cone height seen by the level probe (level of a full runner)">
      <Real unit="m" min="0.001" max="100.0" start="0.5"/>
    </ScalarVariable>
    <!-- index 42 -->
    <ScalarVariable name="A_dt" valueReference="41" causality="parameter" variability="fixed"
      description="Draft-tube cone cross-section">
      <Real unit="m2" min="1e-06" max="1000.0" start="0.07"/>
    </ScalarVariable>
    <!-- index 43 -->
    <ScalarVariable name="V_0" valueReference="42" causality="parameter" variability="fixed"
      description="Air volume of the head-cover / runner pocket at w = w_max">
      <Real unit="m3" min="1e-09" max="1000.0" start="0.01"/>
    </ScalarVariable>
    <!-- index 44 -->
    <ScalarVariable name="z_tw" valueReference="43" causality="parameter" variability="tunable"
      description="Tailwater surface above the level-probe zero (submergence)">
      <Real unit="m" min="0.0" max="1000.0" start="1.5"/>
    </ScalarVariable>
    <!-- index 45 -->
    <ScalarVariable name="V_vessel" valueReference="44" causality="parameter" variability="fixed"
      description="Air vessel volume">
      <Real unit="m3" min="1e-09" max="1000.0" start="0.02"/>
    </ScalarVariable>
    <!-- index 46 -->
    <ScalarVariable name="p_vessel_0" valueReference="45" causality="parameter" variability="fixed"
      description="Initial absolute air vessel pressure">
      <Real unit="Pa" min="1000.0" max="100000000.0" start="600000.0"/>
    </ScalarVariable>
    <!-- index 47 -->
    <ScalarVariable name="C_valve" valueReference="46" causality="parameter" variability="tunable"
      description="ISO 6358 sonic conductance of the air valve">
      <Real unit="m3/(s.Pa)" min="0.0" max="0.001" start="1.95e-09"/>
    </ScalarVariable>
    <!-- index 48 -->
    <ScalarVariable name="b_valve" valueReference="47" causality="parameter" variability="tunable"
      description="ISO 6358 critical pressure ratio of the air valve">
      <Real min="0.0" max="0.999" start="0.35"/>
    </ScalarVariable>
    <!-- index 49 -->
    <ScalarVariable name="tau_valve" valueReference="48" causality="parameter" variability="tunable"
      description="Air valve stroke time constant">
      <Real unit="s" min="0.001" max="100.0" start="0.3"/>
    </ScalarVariable>
    <!-- index 50 -->
    <ScalarVariable name="k_leak" valueReference="49" causality="parameter" variability="tunable"
      description="Leakage coefficient of seals and guide vanes">
      <Real unit="kg/(s.Pa)" min="0.0" max="0.001" start="2.5e-08"/>
    </ScalarVariable>
    <!-- index 51 -->
    <ScalarVariable name="w_esc" valueReference="50" causality="parameter" variability="tunable"
      description="Cone lip level below which air escapes into the tailwater">
      <Real unit="m" min="0.0" max="100.0" start="0.14"/>
    </ScalarVariable>
    <!-- index 52 -->
    <ScalarVariable name="tau_esc" valueReference="51" causality="parameter" variability="tunable"
      description="Time constant of the blow-through under the cone lip">
      <Real unit="s" min="0.001" max="100.0" start="1.0"/>
    </ScalarVariable>
    <!-- index 53 -->
    <ScalarVariable name="w_start" valueReference="52" causality="parameter" variability="fixed"
      description="Water level at the start time (w_max: runner full of water)">
      <Real unit="m" min="0.0" max="100.0" start="0.5"/>
    </ScalarVariable>
    <!-- index 54 -->
    <ScalarVariable name="level_max_ratio" valueReference="53" causality="parameter" variability="tunable"
      description="Normalized level at or below which the level switch max closes (runner blown out)">
      <Real min="0.0" max="1.0" start="0.79"/>
    </ScalarVariable>
    <!-- index 55 -->
    <ScalarVariable name="level_min_ratio" valueReference="54" causality="parameter" variability="tunable"
      description="Normalized level below which the level switch min trips">
      <Real min="0.0" max="1.0" start="0.28"/>
    </ScalarVariable>
    <!-- index 56 -->
    <ScalarVariable name="w_bo_ratio" valueReference="55" causality="parameter" variability="tunable"
      description="Normalized level w_bo / w_max at and below which the runner is entirely in air (phi = 0)">
      <Real min="0.0" max="0.999" start="0.79"/>
    </ScalarVariable>
    <!-- index 57 -->
    <ScalarVariable name="k_vent" valueReference="56" causality="parameter" variability="tunable"
      description="Priming vent coefficient: vent flow k_vent (p_c - p_atm) once synchronized with the air valve command closed">
      <Real unit="kg/(s.Pa)" min="0.0" max="0.001" start="4e-07"/>
    </ScalarVariable>
    <!-- index 58 -->
    <ScalarVariable name="n_s" valueReference="57" causality="parameter" variability="fixed"
      description="Synchronous speed">
      <Real unit="rpm" min="1.0" max="100000.0" start="1500.0"/>
    </ScalarVariable>
    <!-- index 59 -->
    <ScalarVariable name="J" valueReference="58" causality="parameter" variability="tunable"
      description="Moment of inertia of the rotating parts">
      <Real unit="kg.m2" min="0.001" max="100000.0" start="6.0"/>
    </ScalarVariable>
    <!-- index 60 -->
    <ScalarVariable name="T_sfc_max" valueReference="59" causality="parameter" variability="tunable"
      description="Torque limit of the static frequency converter">
      <Real unit="N.m" min="0.0" max="100000.0" start="60.0"/>
    </ScalarVariable>
    <!-- index 61 -->
    <ScalarVariable name="t_ramp" valueReference="60" causality="parameter" variability="tunable"
      description="Time of the SFC speed reference ramp from standstill to n_s">
      <Real unit="s" min="0.01" max="10000.0" start="30.0"/>
    </ScalarVariable>
    <!-- index 62 -->
    <ScalarVariable name="K_omega" valueReference="61" causality="parameter" variability="tunable"
      description="Proportional gain of the SFC speed loop">
      <Real unit="N.m.s" min="0.0" max="100000.0" start="20.0"/>
    </ScalarVariable>
    <!-- index 63 -->
    <ScalarVariable name="sync_tolerance" valueReference="62" causality="parameter" variability="tunable"
      description="Synchronization band: |n - n_s| &lt;= sync_tolerance n_s">
      <Real min="1e-06" max="0.5" start="0.005"/>
    </ScalarVariable>
    <!-- index 64 -->
    <ScalarVariable name="t_sync" valueReference="63" causality="parameter" variability="tunable"
      description="Time in the synchronization band (speed switch on) before the unit synchronizes">
      <Real unit="s" min="0.0" max="100.0" start="1.0"/>
    </ScalarVariable>
    <!-- index 65 -->
    <ScalarVariable name="H_r" valueReference="64" causality="parameter" variability="fixed"
      description="Rated head">
      <Real unit="m" min="0.01" max="10000.0" start="30.0"/>
    </ScalarVariable>
    <!-- index 66 -->
    <ScalarVariable name="Q_r" valueReference="65" causality="parameter" variability="fixed"
      description="Rated flow rate">
      <Real unit="m3/s" min="1e-06" max="1000.0" start="0.09"/>
    </ScalarVariable>
    <!-- index 67 -->
    <ScalarVariable name="eta_r" valueReference="66" causality="parameter" variability="fixed"
      description="Rated pump efficiency">
      <Real min="0.01" max="1.0" start="0.88"/>
    </ScalarVariable>
    <!-- index 68 -->
    <ScalarVariable name="c_0" valueReference="67" causality="parameter" variability="tunable"
      description="Zero-flow (shut-off) torque of the watered runner at n_s as a fraction of P_r / omega_s">
      <Real min="0.0" max="1.0" start="0.4"/>
    </ScalarVariable>
    <!-- index 69 -->
    <ScalarVariable name="c_air" valueReference="68" causality="parameter" variability="tunable"
      description="Torque of the runner in air as a fraction of the watered zero-flow torque">
      <Real min="0.0" max="1.0" start="0.1"/>
    </ScalarVariable>
    <!-- index 70 -->
    <ScalarVariable name="T_f0" valueReference="69" causality="parameter" variability="tunable"
      description="Coulomb friction torque of bearings and seals">
      <Real unit="N.m" min="0.0" max="10000.0" start="1.0"/>
    </ScalarVariable>
    <!-- index 71 -->
    <ScalarVariable name="c_f" valueReference="70" causality="parameter" variability="tunable"
      description="Viscous friction coefficient">
      <Real unit="N.m.s" min="0.0" max="10000.0" start="0.01"/>
    </ScalarVariable>
    <!-- index 72 -->
    <ScalarVariable name="omega_f" valueReference="71" causality="parameter" variability="tunable"
      description="Speed scale of the regularized Coulomb friction T_f0 tanh(omega / omega_f)">
      <Real unit="rad/s" min="1e-06" max="100.0" start="0.1"/>
    </ScalarVariable>
    <!-- index 73 -->
    <ScalarVariable name="H_sh" valueReference="72" causality="parameter" variability="tunable"
      description="Shut-off head of the watered pump at n_s">
      <Real unit="m" min="0.0" max="10000.0" start="39.0"/>
    </ScalarVariable>
    <!-- index 74 -->
    <ScalarVariable name="K_p" valueReference="73" causality="parameter" variability="tunable"
      description="Pump internal loss coefficient (head loss K_p Q|Q|)">
      <Real unit="s2/m5" min="0.0" max="1e12" start="556.0"/>
    </ScalarVariable>
    <!-- index 75 -->
    <ScalarVariable name="K_gv_r" valueReference="74" causality="parameter" variability="tunable"
      description="Guide vane loss coefficient at the reference opening a_r">
      <Real unit="s2/m5" min="1e-06" max="1e12" start="556.0"/>
    </ScalarVariable>
    <!-- index 76 -->
    <ScalarVariable name="a_max" valueReference="75" causality="parameter" variability="fixed"
      description="Full guide vane opening">
      <Real unit="m" min="1e-06" max="10.0" start="0.02"/>
    </ScalarVariable>
    <!-- index 77 -->
    <ScalarVariable name="a_r" valueReference="76" causality="parameter" variability="tunable"
      description="Reference guide vane opening of K_gv_r">
      <Real unit="m" min="1e-06" max="10.0" start="0.012"/>
    </ScalarVariable>
    <!-- index 78 -->
    <ScalarVariable name="v_gv" valueReference="77" causality="parameter" variability="tunable"
      description="Guide vane opening speed per unit command">
      <Real unit="m/s" min="0.0" max="10.0" start="0.001"/>
    </ScalarVariable>
    <!-- index 79 -->
    <ScalarVariable name="T_bv" valueReference="78" causality="parameter" variability="tunable"
      description="Ball valve full stroke time">
      <Real unit="s" min="0.01" max="10000.0" start="10.0"/>
    </ScalarVariable>
    <!-- index 80 -->
    <ScalarVariable name="s_closed" valueReference="79" causality="parameter" variability="tunable"
      description="Ball valve position at and below which the valve is shut (Q = 0)">
      <Real min="0.0" max="0.0999" start="0.001"/>
    </ScalarVariable>
    <!-- index 81 -->
    <ScalarVariable name="zeta_bv_1" valueReference="80" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.1 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="1500.0"/>
    </ScalarVariable>
    <!-- index 82 -->
    <ScalarVariable name="zeta_bv_2" valueReference="81" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.2 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="300.0"/>
    </ScalarVariable>
    <!-- index 83 -->
    <ScalarVariable name="zeta_bv_3" valueReference="82" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.3 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="90.0"/>
    </ScalarVariable>
    <!-- index 84 -->
    <ScalarVariable name="zeta_bv_4" valueReference="83" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.4 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="35.0"/>
    </ScalarVariable>
    <!-- index 85 -->
    <ScalarVariable name="zeta_bv_5" valueReference="84" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.5 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="14.0"/>
    </ScalarVariable>
    <!-- index 86 -->
    <ScalarVariable name="zeta_bv_6" valueReference="85" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.6 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="6.0"/>
    </ScalarVariable>
    <!-- index 87 -->
    <ScalarVariable name="zeta_bv_7" valueReference="86" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.7 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="2.5"/>
    </ScalarVariable>
    <!-- index 88 -->
    <ScalarVariable name="zeta_bv_8" valueReference="87" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.8 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="1.0"/>
    </ScalarVariable>
    <!-- index 89 -->
    <ScalarVariable name="zeta_bv_9" valueReference="88" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 0.9 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="0.4"/>
    </ScalarVariable>
    <!-- index 90 -->
    <ScalarVariable name="zeta_bv_10" valueReference="89" causality="parameter" variability="tunable"
      description="Ball valve loss coefficient zeta at s = 1.0 (interpolated in log space)">
      <Real min="0.0" max="1e12" start="0.1"/>
    </ScalarVariable>
    <!-- index 91 -->
    <ScalarVariable name="A_p" valueReference="90" causality="parameter" variability="tunable"
      description="Pipe cross-section">
      <Real unit="m2" min="1e-06" max="1000.0" start="0.0314"/>
    </ScalarVariable>
    <!-- index 92 -->
    <ScalarVariable name="L" valueReference="91" causality="parameter" variability="tunable"
      description="Pipe length of the rigid water column">
      <Real unit="m" min="0.01" max="100000.0" start="30.0"/>
    </ScalarVariable>
    <!-- index 93 -->
    <ScalarVariable name="H_st" valueReference="92" causality="parameter" variability="tunable"
      description="Static head between headwater and tailwater">
      <Real unit="m" min="-10000.0" max="10000.0" start="27.5"/>
    </ScalarVariable>
    <!-- index 94 -->
    <ScalarVariable name="K_f" valueReference="93" causality="parameter" variability="tunable"
      description="Pipe friction loss coefficient (head loss K_f Q|Q|)">
      <Real unit="s2/m5" min="0.0" max="1e12" start="185.0"/>
    </ScalarVariable>
    <!-- index 95 -->
    <ScalarVariable name="H_trip" valueReference="94" causality="parameter" variability="tunable"
      description="Head above which the max-pressure protection counts">
      <Real unit="m" min="0.01" max="10000.0" start="36.0"/>
    </ScalarVariable>
    <!-- index 96 -->
    <ScalarVariable name="t_trip" valueReference="95" causality="parameter" variability="tunable"
      description="Time in a row above H_trip before the max-pressure trip">
      <Real unit="s" min="0.0" max="100.0" start="2.0"/>
    </ScalarVariable>
    <!-- index 97 -->
    <ScalarVariable name="Q_target" valueReference="96" causality="parameter" variability="tunable"
      description="Target flow rate">
      <Real unit="m3/s" min="1e-06" max="1000.0" start="0.09"/>
    </ScalarVariable>
    <!-- index 98 -->
    <ScalarVariable name="flow_tolerance" valueReference="97" causality="parameter" variability="tunable"
      description="Flow target band as a fraction of Q_target">
      <Real min="0.0" max="1.0" start="0.02"/>
    </ScalarVariable>
    <!-- index 99 -->
    <ScalarVariable name="t_done" valueReference="98" causality="parameter" variability="tunable"
      description="Time in a row at the target flow (synchronized, ball valve open) after which the start-up is done">
      <Real unit="s" min="0.0" max="1000.0" start="15.0"/>
    </ScalarVariable>
    <!-- index 100 -->
    <ScalarVariable name="reverse_flow_min" valueReference="99" causality="parameter" variability="tunable"
      description="Reverse flow rate above which reverse_flow is reported">
      <Real unit="m3/s" min="0.0" max="1.0" start="0.0001"/>
    </ScalarVariable>
    <!-- index 101 -->
    <ScalarVariable name="internal_step" valueReference="100" causality="parameter" variability="tunable"
      description="Longest internal substep; thresholds and timers are resolved to it (at most 0.25 s: the explicit part's stability)">
      <Real unit="s" min="1e-06" max="0.25" start="0.01"/>
    </ScalarVariable>
    <!-- index 102 -->
    <ScalarVariable name="valve_flow_share" valueReference="101" causality="input" variability="continuous"
      description="Share of the air valve's nominal flow it delivers during the step (supply pressure and stroke disturbances; 1: nominal)">
      <Real min="0.0" max="10.0" start="1.0"/>
    </ScalarVariable>
    <!-- index 103 -->
    <ScalarVariable name="headwater_wave" valueReference="102" causality="input" variability="continuous"
      description="Headwater level above its mean during the step, added to the static head H_st (waves and surges)">
      <Real unit="m" min="-2.0" max="2.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 104 -->
    <ScalarVariable name="converter_torque_share" valueReference="103" causality="input" variability="continuous"
      description="Share of its torque limit T_sfc_max the static frequency converter can deliver during the step (1: all; a dip below 1 is a momentary loss of torque)">
      <Real min="0.0" max="1.0" start="1.0"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
