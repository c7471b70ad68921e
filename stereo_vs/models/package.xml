<?xml version="1.0"?>
<!-- Lets Drake's PackageMap resolve package://stereo_vs/... to this folder
     (stereo_vs/robot/tx90.py:add_package registers it). -->
<package format="2">
  <name>stereo_vs</name>
  <version>0.1.0</version>
  <description>Robot models of stereo-vs (Staubli TX90 with a red end-effector marker).</description>
  <maintainer email="stereo-vs@example.org">stereo-vs</maintainer>
  <license>BSD-3-Clause</license>
</package>
