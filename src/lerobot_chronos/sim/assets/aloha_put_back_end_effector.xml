<mujoco model="aloha_put_back_end_effector">
    <!-- ALOHA put-back, end-effector (mocap) scene for the scripted expert; objects as in aloha_put_back.xml. -->
    <include file="scene.xml"/>
    <include file="vx300s_dependencies.xml"/>
    <equality>
        <!-- The grippers follow the mocap bodies; aloha_scripted.load_mocap_physics retunes the torque scale. -->
        <weld body1="mocap_left" body2="vx300s_left/gripper_link" solref="0.01 1" solimp=".25 .25 0.001"/>
        <weld body1="mocap_right" body2="vx300s_right/gripper_link" solref="0.01 1" solimp=".25 .25 0.001"/>
    </equality>
    <worldbody>
        <include file="vx300s_left.xml"/>
        <include file="vx300s_right.xml"/>
        <!-- At these positions (those of gym-aloha's scenes) the welds' relative pose puts the mocap
             frame 13.5 cm ahead of the gripper link, between the fingers. -->
        <body mocap="true" name="mocap_left" pos="0.095 0.50 0.425"/>
        <body mocap="true" name="mocap_right" pos="-0.095 0.50 0.425"/>
        <!-- Pads are painted on the table (no collision); positions as in memory_tasks.PUT_BACK_PADS. -->
        <geom name="pad_origin_0" type="cylinder" size="0.035 0.0005" pos="0.01 0.5 0.0008" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>
        <geom name="pad_origin_1" type="cylinder" size="0.035 0.0005" pos="0.075 0.387 0.0008" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>
        <geom name="pad_origin_2" type="cylinder" size="0.035 0.0005" pos="0.075 0.613 0.0008" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>
        <geom name="pad_middle" type="cylinder" size="0.035 0.0005" pos="0.14 0.5 0.0008" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
        <body name="block" pos="0.01 0.5 0.02">
            <joint name="block_joint" type="free" frictionloss="0.01"/>
            <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
            <geom name="block" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1" condim="4" solimp="2 1 0.01" solref="0.01 1" friction="1 0.005 0.0001"/>
        </body>
    </worldbody>

    <actuator>
        <!-- End-effector scenes command the fingers only; the arms follow the welds. -->
        <position joint="vx300s_left/left_finger" ctrllimited="true" ctrlrange="0.021 0.057" kp="200" user="1"/>
        <position joint="vx300s_left/right_finger" ctrllimited="true" ctrlrange="-0.057 -0.021" kp="200" user="1"/>
        <position joint="vx300s_right/left_finger" ctrllimited="true" ctrlrange="0.021 0.057" kp="200" user="1"/>
        <position joint="vx300s_right/right_finger" ctrllimited="true" ctrlrange="-0.057 -0.021" kp="200" user="1"/>
    </actuator>
</mujoco>
