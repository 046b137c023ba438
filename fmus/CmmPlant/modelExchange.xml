<?xml version="1.0" encoding="UTF-8"?>
<!-- CmmPlant model exchange: what the FMI 3.0 model-exchange description adds to the
     variables of modelDescription.xml (the one source of every other variable).
     Continuous states not exposed there, then one derivative per state in the order of
     the C state vector (config.h: X_MOTOR_ANGLE ... X_FILTER_RATE), value reference
     vr_der_motor_angle + state index. fmus/build.py merges this file; tests check it
     against config.h and against the binary. -->
<ModelExchangeAdditions modelIdentifier="CmmPlant">
  <UnitDefinitions>
    <Unit name="rad/s2"><BaseUnit rad="1" s="-2"/></Unit>
    <Unit name="V/s"><BaseUnit kg="1" m="2" s="-4" A="-1"/></Unit>
    <Unit name="V/s2"><BaseUnit kg="1" m="2" s="-5" A="-1"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <Float64 name="mode1_displacement" valueReference="100" causality="local" variability="continuous" initial="calculated"
      unit="m" description="Modal coordinate of the dominant arm mode (tip deflection share)"/>
    <Float64 name="mode2_displacement" valueReference="101" causality="local" variability="continuous" initial="calculated"
      unit="m" description="Modal coordinate of the second arm mode (tip deflection share)"/>
    <Float64 name="mode3_displacement" valueReference="102" causality="local" variability="continuous" initial="calculated"
      unit="m" description="Modal coordinate of the third arm mode (tip deflection share)"/>
    <Float64 name="mode4_displacement" valueReference="103" causality="local" variability="continuous" initial="calculated"
      unit="m" description="Modal coordinate of the fourth arm mode (tip deflection share)"/>
    <Float64 name="direction_mode_displacement" valueReference="104" causality="local" variability="continuous" initial="calculated"
      unit="m" description="Modal coordinate of the direction-dependent arm mode (tip deflection share)"/>
    <Float64 name="mode1_velocity" valueReference="105" causality="local" variability="continuous" initial="calculated"
      unit="m/s" description="Modal velocity of the dominant arm mode"/>
    <Float64 name="mode2_velocity" valueReference="106" causality="local" variability="continuous" initial="calculated"
      unit="m/s" description="Modal velocity of the second arm mode"/>
    <Float64 name="mode3_velocity" valueReference="107" causality="local" variability="continuous" initial="calculated"
      unit="m/s" description="Modal velocity of the third arm mode"/>
    <Float64 name="mode4_velocity" valueReference="108" causality="local" variability="continuous" initial="calculated"
      unit="m/s" description="Modal velocity of the fourth arm mode"/>
    <Float64 name="direction_mode_velocity" valueReference="109" causality="local" variability="continuous" initial="calculated"
      unit="m/s" description="Modal velocity of the direction-dependent arm mode"/>
    <Float64 name="filter_output" valueReference="110" causality="local" variability="continuous" initial="calculated"
      unit="V" description="Anti-alias low-pass output (accelerometer voltage before offset and noise)"/>
    <Float64 name="filter_rate" valueReference="111" causality="local" variability="continuous" initial="calculated"
      unit="V/s" description="Rate of the anti-alias low-pass output"/>
    <Float64 name="der(motor_angle)" valueReference="200" causality="local" variability="continuous" initial="calculated"
      unit="rad/s" derivative="20" description="Time derivative of motor_angle"/>
    <Float64 name="der(motor_speed)" valueReference="201" causality="local" variability="continuous" initial="calculated"
      unit="rad/s2" derivative="10" description="Time derivative of motor_speed"/>
    <Float64 name="der(carriage_position)" valueReference="202" causality="local" variability="continuous" initial="calculated"
      unit="m/s" derivative="11" description="Time derivative of carriage_position"/>
    <Float64 name="der(carriage_velocity)" valueReference="203" causality="local" variability="continuous" initial="calculated"
      unit="m/s2" derivative="12" description="Time derivative of carriage_velocity"/>
    <Float64 name="der(mode1_displacement)" valueReference="204" causality="local" variability="continuous" initial="calculated"
      unit="m/s" derivative="100" description="Time derivative of mode1_displacement"/>
    <Float64 name="der(mode2_displacement)" valueReference="205" causality="local" variability="continuous" initial="calculated"
      unit="m/s" derivative="101" description="Time derivative of mode2_displacement"/>
    <Float64 name="der(mode3_displacement)" valueReference="206" causality="local" variability="continuous" initial="calculated"
      unit="m/s" derivative="102" description="Time derivative of mode3_displacement"/>
    <Float64 name="der(mode4_displacement)" valueReference="207" causality="local" variability="continuous" initial="calculated"
      unit="m/s" derivative="103" description="Time derivative of mode4_displacement"/>
    <Float64 name="der(direction_mode_displacement)" valueReference="208" causality="local" variability="continuous" initial="calculated"
      unit="m/s" derivative="104" description="Time derivative of direction_mode_displacement"/>
    <Float64 name="der(mode1_velocity)" valueReference="209" causality="local" variability="continuous" initial="calculated"
      unit="m/s2" derivative="105" description="Time derivative of mode1_velocity"/>
    <Float64 name="der(mode2_velocity)" valueReference="210" causality="local" variability="continuous" initial="calculated"
      unit="m/s2" derivative="106" description="Time derivative of mode2_velocity"/>
    <Float64 name="der(mode3_velocity)" valueReference="211" causality="local" variability="continuous" initial="calculated"
      unit="m/s2" derivative="107" description="Time derivative of mode3_velocity"/>
    <Float64 name="der(mode4_velocity)" valueReference="212" causality="local" variability="continuous" initial="calculated"
      unit="m/s2" derivative="108" description="Time derivative of mode4_velocity"/>
    <Float64 name="der(direction_mode_velocity)" valueReference="213" causality="local" variability="continuous" initial="calculated"
      unit="m/s2" derivative="109" description="Time derivative of direction_mode_velocity"/>
    <Float64 name="der(filter_output)" valueReference="214" causality="local" variability="continuous" initial="calculated"
      unit="V/s" derivative="110" description="Time derivative of filter_output"/>
    <Float64 name="der(filter_rate)" valueReference="215" causality="local" variability="continuous" initial="calculated"
      unit="V/s2" derivative="111" description="Time derivative of filter_rate"/>
  </ModelVariables>
  <!-- Outputs that change with the time the importer sets, states and inputs held: the
       accelerometer's noise sample is indexed by time. In model exchange time is a known, so
       both model-exchange descriptions list the independent variable (value reference 0) among
       their dependencies; build.py declares it in the FMI 2.0 one, where it is otherwise implicit
       and has no index to list. -->
  <OutputsDependingOnTime>
    <Output name="accelerometer"/>
  </OutputsDependingOnTime>
</ModelExchangeAdditions>
