"""The rig's URDF, generated from ``config/rig.yaml`` (so its geometry has one home).

Links: ``hub`` (turned by the continuous joint ``hub`` about z, the joint the
encoder's JointState names), ``beam_a`` / ``beam_b`` (clamped at +/- r_h),
``laser`` (the diode on beam A at x_d), ``psd`` (fixed at D along x from
``world``). The beams' bending is not a URDF joint: ``rig_tf_publisher``
publishes ``beam_a -> beam_a_tip`` and ``beam_b -> beam_b_tip`` from the
strain gauges, so RViz shows the deflection (magnified by a factor, for
visibility, stated in that node's parameters).
"""

from __future__ import annotations

from .params import Rig

__all__ = ["urdf_from_rig"]


def urdf_from_rig(rig: Rig, name: str = "hubbeam") -> str:
    r = rig
    L, b, h = r.L, r.b, r.h
    beam = lambda side, sign: f"""
  <link name="beam_{side}">
    <visual>
      <origin xyz="{sign * L / 2:.6f} 0 0" rpy="0 0 0"/>
      <geometry><box size="{L:.6f} {h:.6f} {b:.6f}"/></geometry>
      <material name="fiberglass"><color rgba="0.9 0.85 0.6 1"/></material>
    </visual>
  </link>
  <joint name="beam_{side}_clamp" type="fixed">
    <parent link="hub"/><child link="beam_{side}"/>
    <origin xyz="{sign * r.r_h:.6f} 0 0" rpy="0 0 0"/>
  </joint>"""
    return f"""<?xml version="1.0"?>
<!-- Generated from config/rig.yaml by hubbeam_ros.rig.urdf; do not edit by hand. -->
<robot name="{name}">
  <link name="world"/>
  <link name="hub">
    <visual>
      <geometry><cylinder radius="{r.r_h:.6f}" length="{b:.6f}"/></geometry>
      <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <joint name="hub" type="continuous">
    <parent link="world"/><child link="hub"/>
    <axis xyz="0 0 1"/>
  </joint>{beam("a", 1.0)}{beam("b", -1.0)}
  <link name="laser">
    <visual>
      <geometry><box size="0.02 0.02 0.02"/></geometry>
      <material name="red"><color rgba="0.9 0.1 0.1 1"/></material>
    </visual>
  </link>
  <joint name="laser_mount" type="fixed">
    <parent link="beam_a"/><child link="laser"/>
    <origin xyz="{r.x_d:.6f} 0 0" rpy="0 0 0"/>
  </joint>
  <link name="psd">
    <visual>
      <geometry><box size="0.005 {2 * r.psd_radius:.6f} {2 * r.psd_radius:.6f}"/></geometry>
      <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
  </link>
  <joint name="psd_mount" type="fixed">
    <parent link="world"/><child link="psd"/>
    <origin xyz="{r.D:.6f} 0 0" rpy="0 0 0"/>
  </joint>
</robot>
"""
