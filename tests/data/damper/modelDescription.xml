<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Damper" guid="{7d1c3a52-3e0b-4b7e-9a53-damper000001}"
  generationTool="hand written" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="damper" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="10" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="20" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="c" valueReference="30" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2"/></Outputs>
    <InitialUnknowns><Unknown index="2"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
