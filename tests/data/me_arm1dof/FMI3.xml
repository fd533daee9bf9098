<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="me_arm1dof" instantiationToken="{6F1B3C2E-8A41-4D57-9C0E-3B2A1D7E5F10}"
  description="seed 000's 1-DOF rod as a Model Exchange plant (the testbench's test data)">
  <ModelExchange modelIdentifier="me_arm1dof" canGetAndSetFMUState="true"/>
  <CoSimulation modelIdentifier="me_arm1dof" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="q" valueReference="1" causality="output" variability="continuous" initial="exact" start="0" unit="rad">
      <Alias name="position" description="an alias of q"/>
    </Float64>
    <Float64 name="der(q)" valueReference="2" causality="local" variability="continuous" initial="calculated" derivative="1"/>
    <Float64 name="v" valueReference="3" causality="output" variability="continuous" initial="exact" start="0" unit="rad/s"/>
    <Float64 name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated" derivative="3"/>
    <Float64 name="tau" valueReference="5" causality="input" variability="continuous" start="0" unit="N.m"/>
    <Float64 name="m" valueReference="6" causality="output" variability="continuous" initial="calculated" unit="kg.m2"/>
    <Float64 name="mass" valueReference="7" causality="parameter" variability="fixed" initial="exact" start="10" unit="kg"/>
    <Float64 name="length" valueReference="8" causality="parameter" variability="fixed" initial="exact" start="1" unit="m"/>
    <Float64 name="gravity" valueReference="9" causality="parameter" variability="fixed" initial="exact" start="0" unit="m/s2"/>
    <Float64 name="tau_applied" valueReference="10" causality="output" variability="continuous" initial="calculated" unit="N.m"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1"/>
    <Output valueReference="3"/>
    <Output valueReference="6"/>
    <Output valueReference="10"/>
    <ContinuousStateDerivative valueReference="2"/>
    <ContinuousStateDerivative valueReference="4"/>
  </ModelStructure>
</fmiModelDescription>
