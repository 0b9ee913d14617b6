<mujoco model="aloha_swap">
    <!-- ALOHA swap, joint-space scene: a red and a blue block on two pads, and an empty buffer pad. Loaded with gym-aloha's asset folder, so its files are included by name. -->
    <include file="scene.xml"/>
    <include file="vx300s_dependencies.xml"/>

    <worldbody>
        <include file="vx300s_left.xml"/>
        <include file="vx300s_right.xml"/>

        <!-- Pads are painted on the table (no collision); positions as in memory_tasks.SWAP_PADS and SWAP_BUFFER_PAD. -->
        <geom name="pad_0" type="cylinder" size="0.035 0.0005" pos="0.02 0.42 0.0008" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>
        <geom name="pad_1" type="cylinder" size="0.035 0.0005" pos="0.02 0.58 0.0008" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>
        <geom name="pad_buffer" type="cylinder" size="0.035 0.0005" pos="0.16 0.5 0.0008" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
        <body name="red_block" pos="0.02 0.42 0.02">
            <joint name="red_block_joint" type="free" frictionloss="0.01"/>
            <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
            <geom name="red_block" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1" condim="4" solimp="2 1 0.01" solref="0.01 1" friction="1 0.005 0.0001"/>
        </body>
        <body name="blue_block" pos="0.02 0.58 0.02">
            <joint name="blue_block_joint" type="free" frictionloss="0.01"/>
            <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
            <geom name="blue_block" type="box" size="0.02 0.02 0.02" rgba="0 0.3 1 1" condim="4" solimp="2 1 0.01" solref="0.01 1" friction="1 0.005 0.0001"/>
        </body>
    </worldbody>

    <actuator>
        <!-- Joint-space control with the gains and ranges of gym-aloha's joint-space scenes. -->
        <position joint="vx300s_left/waist" ctrllimited="true" ctrlrange="-3.14158 3.14158" kp="800" user="1" forcelimited="true" forcerange="-150 150"/>
        <position joint="vx300s_left/shoulder" ctrllimited="true" ctrlrange="-1.85005 1.25664" kp="1600" user="1" forcelimited="true" forcerange="-300 300"/>
        <position joint="vx300s_left/elbow" ctrllimited="true" ctrlrange="-1.76278 1.6057" kp="800" user="1" forcelimited="true" forcerange="-100 100"/>
        <position joint="vx300s_left/forearm_roll" ctrllimited="true" ctrlrange="-3.14158 3.14158" kp="10" user="1" forcelimited="true" forcerange="-100 100"/>
        <position joint="vx300s_left/wrist_angle" ctrllimited="true" ctrlrange="-1.8675 2.23402" kp="50" user="1"/>
        <position joint="vx300s_left/wrist_rotate" ctrllimited="true" ctrlrange="-3.14158 3.14158" kp="20" user="1"/>
        <position joint="vx300s_left/left_finger" ctrllimited="true" ctrlrange="0.021 0.057" kp="200" user="1"/>
        <position joint="vx300s_left/right_finger" ctrllimited="true" ctrlrange="-0.057 -0.021" kp="200" user="1"/>
        <position joint="vx300s_right/waist" ctrllimited="true" ctrlrange="-3.14158 3.14158" kp="800" user="1" forcelimited="true" forcerange="-150 150"/>
        <position joint="vx300s_right/shoulder" ctrllimited="true" ctrlrange="-1.85005 1.25664" kp="1600" user="1" forcelimited="true" forcerange="-300 300"/>
        <position joint="vx300s_right/elbow" ctrllimited="true" ctrlrange="-1.76278 1.6057" kp="800" user="1" forcelimited="true" forcerange="-100 100"/>
        <position joint="vx300s_right/forearm_roll" ctrllimited="true" ctrlrange="-3.14158 3.14158" kp="10" user="1" forcelimited="true" forcerange="-100 100"/>
        <position joint="vx300s_right/wrist_angle" ctrllimited="true" ctrlrange="-1.8675 2.23402" kp="50" user="1"/>
        <position joint="vx300s_right/wrist_rotate" ctrllimited="true" ctrlrange="-3.14158 3.14158" kp="20" user="1"/>
        <position joint="vx300s_right/left_finger" ctrllimited="true" ctrlrange="0.021 0.057" kp="200" user="1"/>
        <position joint="vx300s_right/right_finger" ctrllimited="true" ctrlrange="-0.057 -0.021" kp="200" user="1"/>
    </actuator>
</mujoco>
