<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="ServoLoop" guid="{a2d94b7c-3e15-4c8a-b6f0-71e2c95d4a38}"
  description="EG&amp;G-like velocity servo: PI on tacho speed, current amplifier with saturation"
  generationTool="cmmvib (hand-written model description)" version="0.1.0"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="ServoLoop" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canInterpolateInputs="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false">
    <SourceFiles>
      <File name="fmi2Functions.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="A.s/rad"><BaseUnit A="1" s="1" rad="-1"/></Unit>
    <Unit name="A/rad"><BaseUnit A="1" rad="-1"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m/A"><BaseUnit kg="1" m="2" s="-2" A="-1"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/(s.V)"><BaseUnit rad="1" kg="-1" m="-2" s="2" A="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="Events of the model (shown only with logging on)"/>
    <Category name="logStatusWarning" description="Warnings: a request ignored (always shown)"/>
    <Category name="logStatusError" description="Errors: a refused call or value, a failed step (always shown)"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.00025"/>
  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="velocity_command" valueReference="1" causality="input" variability="continuous"
      description="Velocity command from the D/A (reference plus control)">
      <Real unit="V" start="0.0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="motor_speed" valueReference="2" causality="input" variability="continuous"
      description="Tacho (motor) speed">
      <Real unit="rad/s" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="motor_torque" valueReference="10" causality="output" variability="continuous" initial="calculated"
      description="Torque demanded from the motor">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="motor_current" valueReference="11" causality="output" variability="continuous" initial="calculated"
      description="Amplifier output current (after saturation)">
      <Real unit="A"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="speed_reference" valueReference="20" causality="local" variability="continuous" initial="calculated"
      description="Motor speed reference from the clipped command">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="speed_error" valueReference="21" causality="local" variability="continuous" initial="calculated"
      description="Speed reference minus tacho speed">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="speed_error_integral" valueReference="22" causality="local" variability="continuous" initial="calculated"
      description="Integral of the speed error (PI state)">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="current_saturated" valueReference="23" causality="local" variability="continuous" initial="calculated"
      description="1 while the amplifier is at its current limit, else 0">
      <Real/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="speed_gain" valueReference="30" causality="parameter" variability="fixed" initial="exact"
      description="Motor speed per volt of command">
      <Real unit="rad/(s.V)" start="2.5" min="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="proportional_gain" valueReference="31" causality="parameter" variability="fixed" initial="exact"
      description="Proportional gain of the velocity PI">
      <Real unit="A.s/rad" start="3.0" min="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="integral_gain" valueReference="32" causality="parameter" variability="fixed" initial="exact"
      description="Integral gain of the velocity PI">
      <Real unit="A/rad" start="30.0" min="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="current_limit" valueReference="33" causality="parameter" variability="fixed" initial="exact"
      description="Amplifier current limit (saturation)">
      <Real unit="A" start="15.0" min="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="torque_constant" valueReference="34" causality="parameter" variability="fixed" initial="exact"
      description="Motor torque constant">
      <Real unit="N.m/A" start="0.3" min="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="command_limit" valueReference="35" causality="parameter" variability="fixed" initial="exact"
      description="Range of the velocity command (clipped, as a D/A would)">
      <Real unit="V" start="10.0" min="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="1 2"/>
      <Unknown index="4" dependencies="1 2"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
