<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="@NAME@" guid="{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00001}"
  description="Damped oscillator (hand-written FMI 2 test FMU)" generationTool="hand" variableNamingConvention="structured"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="@IDENTIFIER@" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="N/m"/><Unit name="N.s/m"/><Unit name="m"/><Unit name="m/s"/><Unit name="m/s2"/><Unit name="N"/>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="@STEP@"/>
  <ModelVariables>
    <ScalarVariable name="k" valueReference="0" causality="parameter" variability="tunable" initial="exact" description="stiffness"><Real unit="N/m" start="4" min="0"/></ScalarVariable>
    <ScalarVariable name="d" valueReference="1" causality="parameter" variability="tunable" initial="exact" description="damping"><Real unit="N.s/m" start="0.8" min="0"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Real unit="m" start="0"/></ScalarVariable>
    <ScalarVariable name="v0" valueReference="3" causality="parameter" variability="fixed" initial="exact"><Real unit="m/s" start="0"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="4" causality="input" variability="continuous" description="force"><Real unit="N" start="0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="5" causality="local" variability="continuous" initial="calculated"><Real unit="m"/></ScalarVariable>
    <ScalarVariable name="v" valueReference="6" causality="local" variability="continuous" initial="calculated"><Real unit="m/s"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="7" causality="output" variability="continuous" initial="calculated" description="position"><Real unit="m"/></ScalarVariable>
    <ScalarVariable name="s" valueReference="8" causality="output" variability="continuous" initial="calculated" description="position plus velocity"><Real/></ScalarVariable>
    <ScalarVariable name="der(v)" valueReference="9" causality="local" variability="continuous" initial="calculated"><Real unit="m/s2" derivative="7"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="8"/><Unknown index="9"/></Outputs>
    <Derivatives><Unknown index="10"/></Derivatives>
  </ModelStructure>
</fmiModelDescription>
