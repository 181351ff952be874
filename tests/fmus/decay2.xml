<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="@NAME@" guid="{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00002}"
  description="Two decaying states and no inputs (hand-written FMI 2 test FMU)" generationTool="hand"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="@IDENTIFIER@" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="1/s"/></UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="3" stepSize="@STEP@"/>
  <ModelVariables>
    <ScalarVariable name="a" valueReference="0" causality="parameter" variability="tunable" initial="exact"><Real unit="1/s" start="1" min="0"/></ScalarVariable>
    <ScalarVariable name="b" valueReference="1" causality="parameter" variability="tunable" initial="exact"><Real unit="1/s" start="2" min="0"/></ScalarVariable>
    <ScalarVariable name="x1_0" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="x2_0" valueReference="3" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x1" valueReference="4" causality="local" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="x2" valueReference="5" causality="local" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="y" valueReference="6" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="7"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
