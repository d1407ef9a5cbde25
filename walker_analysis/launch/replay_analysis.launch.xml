<?xml version="1.0"?>
<!-- A recorded trial replayed (its recorded topics, /clock with the recorded time) into the live gait
     analysis, with the monitor and optionally the Foxglove view. The bag's derived topics (walker/gait/*, the
     recorded nodes' /diagnostics) are not replayed (derived_topics omit): the live analysis is the one publisher
     of walker/gait/*, and /diagnostics shows the nodes that run:

       ros2 launch walker_analysis replay_analysis.launch.xml bag:=trials/L4 rate_factor:=2.0 -->
<launch>
  <arg name="bag" description="trial bag (directory, .mcap or .db3)"/>
  <arg name="rate_factor" default="1.0" description="bag seconds per wall second"/>
  <arg name="loop" default="false" description="start again at the end"/>
  <arg name="monitor" default="true" description="run the terminal monitor"/>
  <arg name="foxglove" default="false" description="run the Foxglove view (ws://127.0.0.1:8765)"/>

  <node pkg="walker_daq" exec="replay" name="walker_replay">
    <param name="bag" value="$(var bag)"/>
    <param name="rate_factor" value="$(var rate_factor)"/>
    <param name="loop" value="$(var loop)"/>
    <param name="wait_for_subscribers" value="10.0"/>
    <param name="exit_on_end" value="false"/>
    <param name="derived_topics" value="omit"/>
  </node>
  <node pkg="walker_analysis" exec="analysis" name="walker_analysis">
    <param from="$(find-pkg-share walker_analysis)/config/analysis.yaml"/>
  </node>
  <node pkg="walker_analysis" exec="monitor" name="walker_monitor" output="screen" if="$(var monitor)"/>
  <node pkg="walker_analysis" exec="foxglove" name="walker_foxglove" if="$(var foxglove)">
    <param from="$(find-pkg-share walker_analysis)/config/foxglove.yaml"/>
  </node>
</launch>
