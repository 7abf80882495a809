<?xml version="1.0"?>
<package format="2">
  <name>aerobat_drake</name>
  <version>0.1.0</version>
  <description>The Aerobat morphing-wing flapping robot: model files for aerobat_drake.</description>
  <maintainer email="aerobat_drake@localhost">aerobat_drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
