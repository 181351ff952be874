<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="@NAME@" instantiationToken="{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00003}"
  description="Two lags with array variables (hand-written FMI 3 test FMU)" generationTool="hand" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="@IDENTIFIER@" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="s"/>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="@STEP@"/>
  <ModelVariables>
    <Float64 name="time" valueReference="1000" causality="independent" variability="continuous"/>
    <Float64 name="tau" valueReference="0" causality="parameter" variability="tunable" initial="exact" start="0.5" min="0.01" unit="s"/>
    <Float64 name="g" valueReference="1" causality="parameter" variability="tunable" initial="exact" start="1 2" description="gains"><Dimension start="2"/></Float64>
    <Float64 name="x0" valueReference="2" causality="parameter" variability="fixed" initial="exact" start="0 0"><Dimension start="2"/></Float64>
    <Float64 name="u" valueReference="3" causality="input" variability="continuous" start="0 0"><Dimension start="2"/></Float64>
    <Float64 name="x" valueReference="4" causality="local" variability="continuous" initial="calculated"><Dimension start="2"/></Float64>
    <Float64 name="y" valueReference="5" causality="output" variability="continuous" initial="calculated"><Dimension start="3"/></Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="5"/>
  </ModelStructure>
</fmiModelDescription>
