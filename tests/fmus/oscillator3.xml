<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="@NAME@" instantiationToken="{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00001}"
  description="Damped oscillator (hand-written FMI 3 test FMU)" generationTool="hand" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="@IDENTIFIER@" canHandleVariableCommunicationStepSize="true" @COSIM@/>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="@STEP@"/>
  <ModelVariables>
    <Float64 name="time" valueReference="1000" causality="independent" variability="continuous"/>
    <Float64 name="k" valueReference="0" causality="parameter" variability="tunable" initial="exact" start="4" min="0" description="stiffness"/>
    <Float64 name="d" valueReference="1" causality="parameter" variability="tunable" initial="exact" start="0.8" min="0" description="damping"/>
    <Float64 name="x0" valueReference="2" causality="parameter" variability="fixed" initial="exact" start="0"/>
    <Float64 name="v0" valueReference="3" causality="parameter" variability="fixed" initial="exact" start="0"/>
    <Float64 name="u" valueReference="4" causality="input" variability="continuous" start="0" description="force"/>
    <Float64 name="x" valueReference="5" causality="local" variability="continuous" initial="calculated"/>
    <Float64 name="v" valueReference="6" causality="local" variability="continuous" initial="calculated"/>
    <Float64 name="y" valueReference="7" causality="output" variability="continuous" initial="calculated" description="position"/>
    <Float64 name="s" valueReference="8" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="der(v)" valueReference="9" causality="local" variability="continuous" initial="calculated" derivative="6"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="7"/>
    <Output valueReference="8"/>
    <ContinuousStateDerivative valueReference="9"/>
  </ModelStructure>
</fmiModelDescription>
