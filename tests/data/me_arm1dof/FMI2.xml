<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="me_arm1dof" guid="{6F1B3C2E-8A41-4D57-9C0E-3B2A1D7E5F10}"
  description="seed 000's 1-DOF rod as a Model Exchange plant (the testbench's test data)" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="me_arm1dof" canGetAndSetFMUstate="true"/>
  <CoSimulation modelIdentifier="me_arm1dof" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="q" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="0" unit="rad"/></ScalarVariable>
    <ScalarVariable name="der(q)" valueReference="2" causality="local" variability="continuous" initial="calculated"><Real derivative="2"/></ScalarVariable>
    <ScalarVariable name="v" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="0" unit="rad/s"/></ScalarVariable>
    <ScalarVariable name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated"><Real derivative="4"/></ScalarVariable>
    <ScalarVariable name="tau" valueReference="5" causality="input" variability="continuous"><Real start="0" unit="N.m"/></ScalarVariable>
    <ScalarVariable name="m" valueReference="6" causality="output" variability="continuous" initial="calculated"><Real unit="kg.m2"/></ScalarVariable>
    <ScalarVariable name="mass" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real start="10" unit="kg"/></ScalarVariable>
    <ScalarVariable name="length" valueReference="8" causality="parameter" variability="fixed" initial="exact"><Real start="1" unit="m"/></ScalarVariable>
    <ScalarVariable name="gravity" valueReference="9" causality="parameter" variability="fixed" initial="exact"><Real start="0" unit="m/s2"/></ScalarVariable>
    <ScalarVariable name="tau_applied" valueReference="10" causality="output" variability="continuous" initial="calculated"><Real unit="N.m"/></ScalarVariable>
    <ScalarVariable name="position" valueReference="1" causality="output" variability="continuous" initial="calculated" description="an alias of q"><Real unit="rad"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="11" dependencies="6"/>
      <Unknown index="12" dependencies=""/>
    </Outputs>
    <Derivatives>
      <Unknown index="3" dependencies="4"/>
      <Unknown index="5" dependencies="2 6"/>
    </Derivatives>
  </ModelStructure>
</fmiModelDescription>
