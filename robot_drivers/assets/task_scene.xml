<!-- Tabletop task scene of the MuJoCo stand-in: table, square pot with a lift-off lid (handle
     on top), wooden block, scene camera. Table top at z = 0 (world). Geometry constants live in
     robot_drivers/mujoco_sim/task.py; placeholder fields are filled by mujoco_sim/mjcf.py. -->
<mujoco model="hermite_vla_task">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto" balanceinertia="true"/>
  <option timestep="{timestep}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{offwidth}" offheight="{offheight}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5"/>
  </visual>
  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001"/>
    <default class="visual"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <worldbody>
    <light pos="0.4 0 1.5" dir="0 0 -1" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="2 2 0.1" rgba="0.3 0.3 0.32 1"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.8 0.02" rgba="0.75 0.72 0.66 1"
          friction="0.8 0.01 0.001"/>
    <camera name="scene" pos="{scene_cam_pos}" xyaxes="{scene_cam_xyaxes}" fovy="55"/>
    <body name="pot" pos="0.45 -0.1 0">
      <geom name="pot_bottom" type="box" pos="0 0 0.0025" size="{pot_outer} {pot_outer} 0.0025" rgba="0.25 0.27 0.3 1"/>
      <geom name="pot_wall_px" type="box" pos="{wall_off} 0 {wall_z}" size="{wall_half_t} {pot_outer} {wall_z}" rgba="0.3 0.32 0.36 1"/>
      <geom name="pot_wall_nx" type="box" pos="-{wall_off} 0 {wall_z}" size="{wall_half_t} {pot_outer} {wall_z}" rgba="0.3 0.32 0.36 1"/>
      <geom name="pot_wall_py" type="box" pos="0 {wall_off} {wall_z}" size="{pot_outer} {wall_half_t} {wall_z}" rgba="0.3 0.32 0.36 1"/>
      <geom name="pot_wall_ny" type="box" pos="0 -{wall_off} {wall_z}" size="{pot_outer} {wall_half_t} {wall_z}" rgba="0.3 0.32 0.36 1"/>
    </body>
    <body name="lid" pos="0.45 -0.1 {lid_z}">
      <freejoint name="lid_free"/>
      <geom name="lid_plate" type="box" size="{lid_half} {lid_half} {lid_thick}" mass="0.1" rgba="0.55 0.58 0.62 1"/>
      <geom name="lid_handle" type="box" pos="0 0 {handle_z}" size="{handle_half}" mass="0.02" rgba="0.15 0.15 0.15 1"
            friction="1.5 0.02 0.001"/>
    </body>
    <body name="block" pos="0.4 0.12 {block_half}">
      <freejoint name="block_free"/>
      <geom name="block" type="box" size="{block_half} {block_half} {block_half}" mass="0.05" rgba="0.72 0.52 0.3 1"
            friction="1.2 0.02 0.001"/>
    </body>
{arms}
  </worldbody>
  <equality>
{equalities}
  </equality>
  <actuator>
{actuators}
  </actuator>
</mujoco>
