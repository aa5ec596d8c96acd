<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Faulty"
  guid="{6f1b3c52-2d0e-4f7a-9a51-b10a0c7e00fa}"
  description="A test model that crashes (segmentation fault) or hangs on a given input"
  generationTool="pumpturbine-drl (hand-written source FMU)"
  version="1.0"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Faulty"
    canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2_cosimulation.c"/>
      <File name="fmu_core.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>

  <DefaultExperiment startTime="0" stopTime="20" stepSize="1"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"
      description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="press" valueReference="1" causality="input" variability="discrete"
      description="The button: on (1) or off (0) during the step">
      <Real min="0.0" max="1.0" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="presses" valueReference="2" causality="output" variability="discrete" initial="calculated"
      description="The steps with the button on since the start">
      <Real min="0.0" max="20.0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="crash_at" valueReference="3" causality="parameter" variability="fixed" initial="exact"
      description="The count of presses whose step dies of a segmentation fault (0: never)">
      <Real start="0.0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="hang_at" valueReference="4" causality="parameter" variability="fixed" initial="exact"
      description="The count of presses whose step never returns (0: never)">
      <Real start="0.0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="crash_at_start" valueReference="5" causality="parameter" variability="fixed" initial="exact"
      description="The initialization dies of a segmentation fault where this is at least 0.5 (drawn at each reset: some starts crash)">
      <Real start="0.0"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="3"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
