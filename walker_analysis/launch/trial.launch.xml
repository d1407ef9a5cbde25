<?xml version="1.0"?>
<!-- One walking trial: a source of the sensor topics, the live gait analysis, the monitor, the recorder
     (and the Foxglove view on request).

       ros2 launch walker_analysis trial.launch.xml source:=sim
       ros2 launch walker_analysis trial.launch.xml source:=rig record:=true output:=trials/L4
       ros2 launch walker_analysis trial.launch.xml source:=bag bag:=trials/L4 record:=false

     source:=sim  walker_sim (share/walker_sim/config/sim_<params>.yaml: one file per bundled parameter set)
     source:=rig  walker_daq on the Q8 (share/walker_daq/config/daq_hm2l_q8.yaml; daq_source:=emulated without a board)
     source:=bag  walker_daq replaying a recorded trial's sensor topics as if live (its bag source)
     Without ROS launch (pip set-up): `make run` (tools/run_trial.sh) starts the same graph for source:=sim. -->
<launch>
  <arg name="source" default="sim" description="sim | rig | bag"/>
  <arg name="params" default="table5_1" description="walker parameter set (simulator, analysis geometry, recorder)"/>
  <arg name="bag" default="" description="trial bag for source:=bag"/>
  <arg name="daq_source" default="hardware" description="source:=rig: hardware (Quanser HIL) or emulated"/>
  <arg name="duration" default="30.0" description="s of trial for the simulator and the monitor (0: until stopped)"/>
  <arg name="record" default="true" description="record the trial as a bag (walker_record)"/>
  <arg name="output" default="" description="bag directory of the recording (empty: walker_label_time here)"/>
  <arg name="monitor" default="true" description="run the terminal monitor"/>
  <arg name="foxglove" default="false" description="run the Foxglove view (ws://127.0.0.1:8765)"/>

  <node pkg="walker_sim" exec="sim" name="walker_sim" if="$(equals $(var source) sim)">
    <param from="$(find-pkg-share walker_sim)/config/sim_$(var params).yaml"/>
    <param name="duration" value="$(var duration)"/>
    <!-- the trial starts once every consumer has subscribed: the analysis, and the monitor, recorder, view if run -->
    <param name="wait_for_subscribers"
           value="$(eval &quot;1 + ('$(var monitor)' == 'true') + ('$(var record)' == 'true') + ('$(var foxglove)' == 'true')&quot;)"/>
  </node>
  <node pkg="walker_daq" exec="daq" name="walker_daq" if="$(equals $(var source) rig)">
    <param from="$(find-pkg-share walker_daq)/config/daq_hm2l_q8.yaml"/>
    <param name="source" value="$(var daq_source)"/>
    <param name="emulated.params" value="$(var params)"/>
    <!-- the acquisition starts once the analysis, and the monitor, recorder, view if run, have subscribed -->
    <param name="wait_for_subscribers"
           value="$(eval &quot;1 + ('$(var monitor)' == 'true') + ('$(var record)' == 'true') + ('$(var foxglove)' == 'true')&quot;)"/>
  </node>
  <node pkg="walker_daq" exec="daq" name="walker_daq" if="$(equals $(var source) bag)">
    <param from="$(find-pkg-share walker_daq)/config/daq_hm2l_q8.yaml"/>
    <param name="source" value="bag"/>
    <param name="bag" value="$(var bag)"/>
    <param name="bag_wait_for_subscribers" value="10.0"/>
  </node>

  <node pkg="walker_analysis" exec="analysis" name="walker_analysis">
    <param from="$(find-pkg-share walker_analysis)/config/analysis.yaml"/>
    <param name="params" value="$(var params)"/>
  </node>
  <node pkg="walker_daq" exec="record" name="walker_record" if="$(var record)">
    <param from="$(find-pkg-share walker_analysis)/config/record.yaml"/>
    <param name="output" value="$(var output)"/>
    <param name="params" value="$(var params)"/>
  </node>
  <node pkg="walker_analysis" exec="monitor" name="walker_monitor" output="screen" if="$(var monitor)">
    <param name="duration" value="$(var duration)"/>
  </node>
  <node pkg="walker_analysis" exec="foxglove" name="walker_foxglove" if="$(var foxglove)">
    <param from="$(find-pkg-share walker_analysis)/config/foxglove.yaml"/>
  </node>
</launch>
