<?xml version="1.0"?>
<package format="2">
  <name>ram_drake_models</name>
  <version>0.1.0</version>
  <description>Robot, furniture and object models for ram_drake: a Franka Panda arm and hand, a table,
    and the task suite's objects. Resolve as package://ram_drake_models/...</description>
  <maintainer email="ram-drake@example.org">ram_drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
