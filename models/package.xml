<?xml version="1.0"?>
<package format="2">
  <name>drake_mpfc</name>
  <version>0.1.0</version>
  <description>
    Robot descriptions of drake_mpfc: the planar two-link arm with geared
    motors of the robot path-following example (Faulwasser 2012, Sec. 5.2.2).
  </description>
  <maintainer email="drake-mpfc@example.org">drake_mpfc</maintainer>
  <license>BSD-3-Clause</license>
</package>
