<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="BlowOut"
  guid="{6f1b3c52-2d0e-4f7a-9a51-b10a0c7e0001}"
  description="Blow-out of a pump-turbine runner with compressed air (lab scale)"
  generationTool="pumpturbine-drl (hand-written source FMU)"
  version="1.0"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="BlowOut"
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
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="120" stepSize="1"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"
      description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="air_valve_cmd" valueReference="1" causality="input" variability="continuous"
      description="Air valve command u: 0 closed, 1 open (values in between throttle)">
      <Real min="0.0" max="1.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="water_level" valueReference="2" causality="output" variability="continuous" initial="calculated"
      description="Water level w in the draft-tube cone above the cone lip (range for the default w_max)">
      <Real unit="m" min="0.0" max="0.5"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="water_level_norm" valueReference="3" causality="output" variability="continuous" initial="calculated"
      description="Normalized water level w/w_max">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="air_mass_total" valueReference="4" causality="output" variability="continuous" initial="calculated"
      description="Total air mass blown in since the start, M_air">
      <Real unit="kg" min="0.0" max="0.25"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="prev_air_valve_cmd" valueReference="5" causality="output" variability="discrete" initial="calculated"
      description="Air valve command applied during the last communication step (clipped to [0, 1])">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="air_valve_position" valueReference="6" causality="output" variability="continuous" initial="calculated"
      description="Air valve stroke position y">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="air_mass_flow_in" valueReference="7" causality="output" variability="continuous" initial="calculated"
      description="Air mass flow through the valve into the cushion">
      <Real unit="kg/s" min="0.0" max="0.01"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="air_mass_flow_leak" valueReference="8" causality="output" variability="continuous" initial="calculated"
      description="Air mass flow lost through seals and guide vanes">
      <Real unit="kg/s" min="0.0" max="0.01"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="air_mass_flow_escape" valueReference="9" causality="output" variability="continuous" initial="calculated"
      description="Air mass flow blowing through under the cone lip into the tailwater">
      <Real unit="kg/s" min="0.0" max="0.1"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="cushion_pressure" valueReference="10" causality="output" variability="continuous" initial="calculated"
      description="Absolute air cushion pressure p_c">
      <Real unit="Pa" min="0.0" max="300000.0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="vessel_pressure" valueReference="11" causality="output" variability="continuous" initial="calculated"
      description="Absolute air vessel pressure p_v">
      <Real unit="Pa" min="0.0" max="2000000.0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="level_switch_max" valueReference="12" causality="output" variability="discrete" initial="calculated"
      description="1 when the runner counts as blown out: w &lt;= level_max_ratio w_max">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="level_switch_min" valueReference="13" causality="output" variability="discrete" initial="calculated"
      description="1 when the level is below the minimum: w &lt; level_min_ratio w_max (air escapes)">
      <Real min="0.0" max="1.0"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="rho_water" valueReference="14" causality="parameter" variability="fixed"
      description="Water density">
      <Real unit="kg/m3" min="1.0" max="2000.0" start="998.0"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="g" valueReference="15" causality="parameter" variability="fixed"
      description="Gravitational acceleration">
      <Real unit="m/s2" min="0.1" max="100.0" start="9.81"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="R_air" valueReference="16" causality="parameter" variability="fixed"
      description="Specific gas constant of air">
      <Real unit="J/(kg.K)" min="1.0" max="10000.0" start="287.05"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="T_air" valueReference="17" causality="parameter" variability="fixed"
      description="Air temperature (isothermal cushion and vessel)">
      <Real unit="K" min="1.0" max="1000.0" start="293.15"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="T_ref" valueReference="18" causality="parameter" variability="fixed"
      description="ISO 6358 reference temperature">
      <Real unit="K" min="1.0" max="1000.0" start="293.15"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="rho_ref" valueReference="19" causality="parameter" variability="fixed"
      description="ISO 6358 reference air density">
      <Real unit="kg/m3" min="0.01" max="100.0" start="1.185"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="p_atm" valueReference="20" causality="parameter" variability="fixed"
      description="Atmospheric pressure on the vented tailwater">
      <Real unit="Pa" min="1000.0" max="1000000.0" start="101300.0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="w_max" valueReference="21" causality="parameter" variability="fixed"
      description="Cone height seen by the level probe (level of a full runner)">
      <Real unit="m" min="0.001" max="100.0" start="0.5"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="A_dt" valueReference="22" causality="parameter" variability="fixed"
      description="Draft-tube cone cross-section">
      <Real unit="m2" min="1e-06" max="1000.0" start="0.07"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="V_0" valueReference="23" causality="parameter" variability="fixed"
      description="Air volume of the head-cover / runner pocket at w = w_max">
      <Real unit="m3" min="1e-09" max="1000.0" start="0.01"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="z_tw" valueReference="24" causality="parameter" variability="tunable"
      description="Tailwater surface above the level-probe zero (submergence)">
      <Real unit="m" min="0.0" max="1000.0" start="1.5"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="V_vessel" valueReference="25" causality="parameter" variability="fixed"
      description="Air vessel volume">
      <Real unit="m3" min="1e-09" max="1000.0" start="0.02"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="p_vessel_0" valueReference="26" causality="parameter" variability="fixed"
      description="Initial absolute air vessel pressure">
      <Real unit="Pa" min="1000.0" max="100000000.0" start="600000.0"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="C_valve" valueReference="27" causality="parameter" variability="tunable"
      description="ISO 6358 sonic conductance of the air valve">
      <Real unit="m3/(s.Pa)" min="0.0" max="0.001" start="1.95e-09"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="b_valve" valueReference="28" causality="parameter" variability="tunable"
      description="ISO 6358 critical pressure ratio of the air valve">
      <Real min="0.0" max="0.999" start="0.35"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="tau_valve" valueReference="29" causality="parameter" variability="tunable"
      description="Air valve stroke time constant">
      <Real unit="s" min="0.001" max="100.0" start="0.3"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="k_leak" valueReference="30" causality="parameter" variability="tunable"
      description="Leakage coefficient of seals and guide vanes">
      <Real unit="kg/(s.Pa)" min="0.0" max="0.001" start="2.5e-08"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="w_esc" valueReference="31" causality="parameter" variability="tunable"
      description="Cone lip level below which air escapes into the tailwater">
      <Real unit="m" min="0.0" max="100.0" start="0.14"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="tau_esc" valueReference="32" causality="parameter" variability="tunable"
      description="Time constant of the blow-through under the cone lip">
      <Real unit="s" min="0.001" max="100.0" start="1.0"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="w_start" valueReference="33" causality="parameter" variability="fixed"
      description="Water level at the start time">
      <Real unit="m" min="0.0" max="100.0" start="0.5"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="level_max_ratio" valueReference="34" causality="parameter" variability="tunable"
      description="Normalized level at or below which the runner counts as blown out">
      <Real min="0.0" max="1.0" start="0.79"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="level_min_ratio" valueReference="35" causality="parameter" variability="tunable"
      description="Normalized level below which the minimum level switch trips">
      <Real min="0.0" max="1.0" start="0.28"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="solver_tolerance" valueReference="36" causality="parameter" variability="tunable"
      description="Relative tolerance of the embedded Dormand-Prince 5(4) integrator">
      <Real min="1e-300" max="0.1" start="1e-08"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="valve_flow_share" valueReference="37" causality="input" variability="continuous"
      description="Share of the air valve's nominal flow it delivers during the step (supply pressure and stroke disturbances; 1: nominal)">
      <Real min="0.0" max="10.0" start="1.0"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="tailwater_wave" valueReference="38" causality="input" variability="continuous"
      description="Tailwater level above its mean z_tw during the step (waves and surges)">
      <Real unit="m" min="-1.0" max="1.0" start="0.0"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
