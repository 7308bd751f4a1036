<!-- NAO V5 standing on a flat floor: the scene the simulator, the CLI and the tests load. -->
<mujoco model="nao_v5_scene">
  <include file="nao_v5.xml"/>

  <statistic center="0 0 0.3" extent="0.8"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="140" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="5 5" texuniform="true" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <!-- The floor is collision class 1 (contype 1, conaffinity 1): every robot geom touches it. -->
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"/>
    <!-- "track": a world camera in trackcom mode follows the CoM of the whole model (the robot),
         keeping its offset and orientation; pos is given for the compile pose (CoM at z ~ 0.29). -->
    <camera name="track" mode="trackcom" pos="1.1 0.75 0.42" xyaxes="-0.563 0.826 0 -0.074 -0.051 0.996"/>
    <camera name="side" mode="targetbody" target="torso" pos="0 -1.2 0.4"/>
  </worldbody>
</mujoco>
