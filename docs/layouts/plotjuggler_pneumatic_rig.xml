<?xml version='1.0' encoding='UTF-8'?>
<!-- The papers' panels of a pneumatic_rig bag (root namespace), PlotJuggler 3 layout:
     Layout > Load layout after loading the bag's .mcap (docs/RECORDING.md, "Bags ROS tools open").
     Joint states are named by joint (/encoder/position/piston/position), as PlotJuggler's ROS
     parser names them; the error is a custom series, e = r - y at each encoder sample. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="pneumatic rig" containers="1">
   <Container>
    <DockSplitter orientation="-" count="5" sizes="0.2;0.2;0.2;0.2;0.2">
     <DockArea name="Position and setpoint [m]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range bottom="0.000000" top="1.000000" left="0.000000" right="1.000000"/>
       <limitY/>
       <curve name="/setpoint/data" color="#7f7f7f"/>
       <curve name="/encoder/position/piston/position" color="#1f77b4"/>
       <curve name="/piston/state/piston/position" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="Error e = r - y [m]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range bottom="0.000000" top="1.000000" left="0.000000" right="1.000000"/>
       <limitY/>
       <curve name="tracking_error" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Pressures [Pa abs]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range bottom="0.000000" top="1.000000" left="0.000000" right="1.000000"/>
       <limitY/>
       <curve name="/chamber_a/pressure/fluid_pressure" color="#d62728"/>
       <curve name="/chamber_b/pressure/fluid_pressure" color="#1f77b4"/>
       <curve name="/supply/pressure/fluid_pressure" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="Control effort u and duty cycles [-]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range bottom="-1.100000" top="1.100000" left="0.000000" right="1.000000"/>
       <limitY min="-1.1" max="1.1"/>
       <curve name="/control_effort/data" color="#2ca02c"/>
       <curve name="/valve_a/duty_cycle/data" color="#d62728"/>
       <curve name="/valve_b/duty_cycle/data" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Valve gates">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Steps">
       <range bottom="-0.100000" top="1.100000" left="0.000000" right="1.000000"/>
       <limitY min="-0.1" max="1.1"/>
       <curve name="/valve_a/gate/data" color="#d62728"/>
       <curve name="/valve_b/gate/data" color="#1f77b4"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins/>
 <customMathEquations>
  <snippet name="tracking_error" language="lua">
   <global></global>
   <function>return v1 - value</function>
   <linked_source>/encoder/position/piston/position</linked_source>
   <additional_sources>
    <v1>/setpoint/data</v1>
   </additional_sources>
  </snippet>
 </customMathEquations>
 <snippets/>
</root>
