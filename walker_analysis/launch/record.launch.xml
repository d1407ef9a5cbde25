<?xml version="1.0"?>
<!-- The recorder alone, next to a running trial graph (rig, simulator or replay):

       ros2 launch walker_analysis record.launch.xml output:=trials/L4 trial_label:=L#4 params:=trial_L4 -->
<launch>
  <arg name="output" default="" description="bag directory, must not exist (empty: walker_label_time here)"/>
  <arg name="storage" default="mcap" description="mcap | sqlite3"/>
  <arg name="trial_label" default="" description="e.g. L#4"/>
  <arg name="params" default="" description="walker parameter set (empty: the one the simulator reports)"/>
  <arg name="operator_notes" default="" description="free text"/>

  <node pkg="walker_daq" exec="record" name="walker_record" output="screen">
    <param from="$(find-pkg-share walker_analysis)/config/record.yaml"/>
    <param name="output" value="$(var output)"/>
    <param name="storage" value="$(var storage)"/>
    <param name="trial_label" value="$(var trial_label)"/>
    <param name="params" value="$(var params)"/>
    <param name="operator_notes" value="$(var operator_notes)"/>
  </node>
</launch>
