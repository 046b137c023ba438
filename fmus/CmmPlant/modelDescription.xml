<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="CmmPlant" guid="{6f3c2a1e-8d4b-4e37-9a2c-5b1d0c7e9f01}"
  description="X axis of a horizontal-arm CMM: motor, belt, carriage, direction- and extension-dependent arm modes, accelerometer with anti-alias filter"
  generationTool="cmmvib (hand-written model description)" version="0.1.0"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="CmmPlant" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canInterpolateInputs="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false">
    <SourceFiles>
      <File name="fmi2Functions.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="V.s2/m"><BaseUnit kg="1" m="1" s="-1" A="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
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
    <ScalarVariable name="motor_torque" valueReference="1" causality="input" variability="continuous"
      description="Torque of the X-axis servo motor on the rotor">
      <Real unit="N.m" start="0.0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="disturbance_force" valueReference="2" causality="input" variability="continuous"
      description="External force on the carriage in +X">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="arm_extension" valueReference="3" causality="input" variability="continuous"
      description="Horizontal-arm extension: 0 fully retracted (0,0,0), 1 fully extended (0,0,Zmax)">
      <Real start="1.0" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="motor_speed" valueReference="10" causality="output" variability="continuous" initial="calculated"
      description="Motor (tacho) speed">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="carriage_position" valueReference="11" causality="output" variability="continuous" initial="calculated"
      description="Carriage position along X">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="carriage_velocity" valueReference="12" causality="output" variability="continuous" initial="calculated"
      description="Carriage velocity along X">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="carriage_acceleration" valueReference="13" causality="output" variability="continuous" initial="calculated"
      description="Carriage (rigid-body) acceleration along X">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="tip_acceleration" valueReference="14" causality="output" variability="continuous" initial="calculated"
      description="Acceleration of the arm tip along X: carriage acceleration plus modal accelerations">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="accelerometer" valueReference="15" causality="output" variability="continuous" initial="calculated"
      description="Accelerometer signal after the anti-alias low-pass, with offset and noise">
      <Real unit="V"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="motor_angle" valueReference="20" causality="local" variability="continuous" initial="calculated"
      description="Motor rotor angle">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="belt_force" valueReference="21" causality="local" variability="continuous" initial="calculated"
      description="Belt tension force on the carriage">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="travel_direction" valueReference="22" causality="local" variability="continuous" initial="calculated"
      description="Direction of travel (+1 or -1) that selects the direction-dependent mode">
      <Real/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="mode1_frequency" valueReference="23" causality="local" variability="continuous" initial="calculated"
      description="Current natural frequency of the dominant arm mode">
      <Real unit="Hz"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="tip_deflection" valueReference="24" causality="local" variability="continuous" initial="calculated"
      description="Arm-tip deflection along X relative to the carriage (sum of modal coordinates)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="accelerometer_noise" valueReference="25" causality="local" variability="continuous" initial="calculated"
      description="Noise sample added to the accelerometer signal">
      <Real unit="V"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="motor_inertia" valueReference="30" causality="parameter" variability="fixed" initial="exact"
      description="Rotor + pulley inertia">
      <Real unit="kg.m2" start="2e-4" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="pulley_radius" valueReference="31" causality="parameter" variability="fixed" initial="exact"
      description="Drive pulley radius">
      <Real unit="m" start="0.02" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="belt_stiffness" valueReference="32" causality="parameter" variability="fixed" initial="exact"
      description="Belt stiffness between pulley surface and carriage (belt tension)">
      <Real unit="N/m" start="3e6" min="0" max="1e+09"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="belt_damping" valueReference="33" causality="parameter" variability="fixed" initial="exact"
      description="Belt damping">
      <Real unit="N.s/m" start="300.0" min="0" max="1e+06"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="carriage_mass" valueReference="34" causality="parameter" variability="fixed" initial="exact"
      description="Carriage + column mass">
      <Real unit="kg" start="15.0" min="0" max="10000"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="guide_damping" valueReference="35" causality="parameter" variability="fixed" initial="exact"
      description="Viscous damping of the X guide">
      <Real unit="N.s/m" start="20.0" min="0" max="1e+06"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="mode1_frequency_retracted" valueReference="40" causality="parameter" variability="fixed" initial="exact"
      description="Dominant arm mode frequency, arm retracted">
      <Real unit="Hz" start="19.0" min="0" max="150"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="mode1_frequency_extended" valueReference="41" causality="parameter" variability="fixed" initial="exact"
      description="Dominant arm mode frequency, arm extended">
      <Real unit="Hz" start="15.0" min="0" max="150"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="mode1_participation_retracted" valueReference="42" causality="parameter" variability="fixed" initial="exact"
      description="Dominant mode participation factor, arm retracted">
      <Real start="0.45" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="mode1_participation_extended" valueReference="43" causality="parameter" variability="fixed" initial="exact"
      description="Dominant mode participation factor, arm extended">
      <Real start="0.77" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="mode1_damping_ratio" valueReference="44" causality="parameter" variability="fixed" initial="exact"
      description="Dominant mode damping ratio">
      <Real start="0.015" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="mode2_frequency" valueReference="45" causality="parameter" variability="fixed" initial="exact"
      description="Second arm mode frequency (absent retracted)">
      <Real unit="Hz" start="21.2" min="0" max="150"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="mode2_participation_extended" valueReference="46" causality="parameter" variability="fixed" initial="exact"
      description="Second mode participation at full extension (grows linearly from 0)">
      <Real start="0.12" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="mode2_damping_ratio" valueReference="47" causality="parameter" variability="fixed" initial="exact"
      description="Second mode damping ratio">
      <Real start="0.015" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="mode3_frequency" valueReference="48" causality="parameter" variability="fixed" initial="exact"
      description="Third arm mode frequency (absent retracted)">
      <Real unit="Hz" start="26.5" min="0" max="150"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="mode3_participation_extended" valueReference="49" causality="parameter" variability="fixed" initial="exact"
      description="Third mode participation at full extension (grows linearly from 0)">
      <Real start="0.1" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="mode3_damping_ratio" valueReference="50" causality="parameter" variability="fixed" initial="exact"
      description="Third mode damping ratio">
      <Real start="0.015" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="mode4_frequency" valueReference="51" causality="parameter" variability="fixed" initial="exact"
      description="Fourth arm mode frequency (absent retracted)">
      <Real unit="Hz" start="34.2" min="0" max="150"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="mode4_participation_extended" valueReference="52" causality="parameter" variability="fixed" initial="exact"
      description="Fourth mode participation at full extension (grows linearly from 0)">
      <Real start="0.15" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="mode4_damping_ratio" valueReference="53" causality="parameter" variability="fixed" initial="exact"
      description="Fourth mode damping ratio">
      <Real start="0.015" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="direction_mode_frequency" valueReference="54" causality="parameter" variability="fixed" initial="exact"
      description="Frequency of the direction-dependent mode">
      <Real unit="Hz" start="30.8" min="0" max="150"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="direction_mode_participation" valueReference="55" causality="parameter" variability="fixed" initial="exact"
      description="Participation of the direction-dependent mode when present">
      <Real start="0.35" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="direction_mode_damping_ratio" valueReference="56" causality="parameter" variability="fixed" initial="exact"
      description="Damping ratio of the direction-dependent mode">
      <Real start="0.015" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="direction_mode_direction" valueReference="57" causality="parameter" variability="fixed" initial="exact"
      description="Direction of travel in which the direction-dependent mode is present: +1 (+X) or -1 (-X)">
      <Real start="1.0" min="-1" max="1"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="direction_threshold" valueReference="58" causality="parameter" variability="fixed" initial="exact"
      description="Carriage speed beyond which the travel direction switches">
      <Real unit="m/s" start="1e-3" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="initial_direction" valueReference="59" causality="parameter" variability="fixed" initial="exact"
      description="Travel direction assumed before the first move">
      <Real start="1.0" min="-1" max="1"/>
    </ScalarVariable>
    <!-- index 42 -->
    <ScalarVariable name="accelerometer_sensitivity" valueReference="60" causality="parameter" variability="fixed" initial="exact"
      description="Accelerometer sensitivity (1000 mV/g)">
      <Real unit="V.s2/m" start="0.10197162129779283" min="0" max="100"/>
    </ScalarVariable>
    <!-- index 43 -->
    <ScalarVariable name="antialias_cutoff" valueReference="61" causality="parameter" variability="fixed" initial="exact"
      description="Cut-off frequency of the second-order anti-alias low-pass">
      <Real unit="Hz" start="50.0" min="0" max="800"/>
    </ScalarVariable>
    <!-- index 44 -->
    <ScalarVariable name="antialias_damping_ratio" valueReference="62" causality="parameter" variability="fixed" initial="exact"
      description="Damping ratio of the anti-alias low-pass (0.7071: Butterworth)">
      <Real start="0.7071067811865476" min="0" max="2"/>
    </ScalarVariable>
    <!-- index 45 -->
    <ScalarVariable name="accelerometer_offset" valueReference="63" causality="parameter" variability="fixed" initial="exact"
      description="Accelerometer offset (non-zero mean of the signal)">
      <Real unit="V" start="0.05" min="-10" max="10"/>
    </ScalarVariable>
    <!-- index 46 -->
    <ScalarVariable name="accelerometer_noise_std" valueReference="64" causality="parameter" variability="fixed" initial="exact"
      description="Standard deviation of the broadband accelerometer noise">
      <Real unit="V" start="0.005" min="0" max="10"/>
    </ScalarVariable>
    <!-- index 47 -->
    <ScalarVariable name="noise_seed" valueReference="65" causality="parameter" variability="fixed" initial="exact"
      description="Seed of the accelerometer noise (reproducible)">
      <Integer start="1"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies="2"/>
      <Unknown index="8" dependencies="2 3"/>
      <Unknown index="9" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
      <Unknown index="9"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
