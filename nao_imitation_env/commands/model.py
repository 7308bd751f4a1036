"""``nao-imitate model``: a readable summary of the NAO V5 model (joints, mass, CoM, feet)."""

from __future__ import annotations

import argparse
import json
import math

HELP = "summarise the NAO V5 model: joints and ranges, velocity limits, mass, CoM heights, feet"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def summarise() -> dict:
    """The model's facts as a dict (lengths m, angles rad, masses kg, forces N m)."""
    import mujoco

    from nao_imitation_env.robot import NaoModel
    from nao_imitation_env.robot import constants as c

    nao = NaoModel.load()
    m = nao.mj_model
    d = mujoco.MjData(m)
    torso, sole = nao.mj_body_id("torso"), nao.mj_site_id(c.SOLE_SITES["left"])
    ankle = nao.mj_body_id(c.FOOT_BODIES["left"])

    def pose(qpos) -> dict:
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        sole_z = d.site_xpos[sole][2]
        com = d.subtree_com[torso]
        return {
            "torso_above_sole_m": float(d.xpos[torso][2] - sole_z),
            "com_above_sole_m": float(com[2] - sole_z),
            "com_ahead_of_ankles_m": float(com[0] - d.xpos[ankle][0]),
        }

    zero = m.qpos0.copy()
    arms_down = zero.copy()
    for name, value in (
        ("LShoulderPitch", math.pi / 2),
        ("RShoulderPitch", math.pi / 2),
        ("LShoulderRoll", 0.1),
        ("RShoulderRoll", -0.1),
    ):
        arms_down[nao.mj_qpos_idx[c.JOINT_NAMES.index(name)]] = value
    joints = []
    for i, name in enumerate(c.JOINT_NAMES):
        row = {
            "name": name,
            "min_rad": float(c.Q_MIN_RAD[i]),
            "max_rad": float(c.Q_MAX_RAD[i]),
            "vmax_rad_s": float(c.V_MAX_RAD_S[i]),
            "stand_rad": float(nao.stand_joints_rad()[i]),
        }
        if name in c.ACTUATOR_NAMES:
            act = m.actuator(name)
            row["kp_nm_per_rad"] = float(act.gainprm[0])
            row["force_max_nm"] = float(act.forcerange[1])
        else:
            row["follows"] = c.HIP_YAW_PITCH_PAIR[0]
        joints.append(row)
    return {
        "model_xml": c.MODEL_XML.name,
        "scene_xml": c.SCENE_XML.name,
        "timestep_s": float(m.opt.timestep),
        "integrator": mujoco.mjtIntegrator(m.opt.integrator).name.removeprefix("mjINT_").lower(),
        "mass_kg": float(mujoco.mj_getTotalmass(m)),
        "bodies": m.nbody - 1,
        "joints": joints,
        "actuators": m.nu,
        "zero_pose": pose(zero),
        "arms_down": pose(arms_down),
        "stand": pose(nao.stand_qpos()),
        "stand_torso_height_m": float(nao.stand_qpos()[2]),
        "sole": {
            "x_m": list(c.SOLE_X_M),
            "y_left_m": list(c.SOLE_Y_LEFT_M),
            "y_right_m": list(c.SOLE_Y_RIGHT_M),
            "foot_height_m": c.FOOT_HEIGHT_M,
            "fsr": [n for names in c.FSR_NAMES.values() for n in names],
        },
    }


def format_summary(s: dict) -> str:
    """The summary as text for a person (degrees for angles)."""
    lines = [
        f"NAO V5 (H25) model: {s['model_xml']} "
        f"(MuJoCo scene {s['scene_xml']}, same file in pinocchio)",
        f"  {s['bodies']} bodies, mass {s['mass_kg']:.5f} kg, {len(s['joints'])} joints, "
        f"{s['actuators']} position servos, "
        f"timestep {s['timestep_s'] * 1e3:g} ms ({s['integrator']})",
        "",
        f"  {'joint':<15}{'range (deg)':>19}{'vmax (rad/s)':>14}{'kp (N m/rad)':>14}"
        f"{'force (N m)':>13}{'stand (deg)':>13}",
    ]
    for j in s["joints"]:
        rng = f"{math.degrees(j['min_rad']):7.1f} .. {math.degrees(j['max_rad']):6.1f}"
        if "follows" in j:
            servo = f"{'follows ' + j['follows']:>27}"
        else:
            servo = f"{j['kp_nm_per_rad']:14.1f}{j['force_max_nm']:13.2f}"
        lines.append(
            f"  {j['name']:<15}{rng:>19}{j['vmax_rad_s']:14.2f}{servo}"
            f"{math.degrees(j['stand_rad']):13.1f}"
        )
    lines.append("")
    for key, label in (
        ("zero_pose", "zero pose (legs straight, arms forward)"),
        ("arms_down", "arms down (ShoulderPitch 90 deg, ShoulderRoll +-5.7 deg)"),
        ("stand", "stand keyframe"),
    ):
        p = s[key]
        lines.append(
            f"  {label}: torso {p['torso_above_sole_m'] * 1e3:.1f} mm above the sole, "
            f"CoM {p['com_above_sole_m'] * 1e3:.1f} mm above, "
            f"{p['com_ahead_of_ankles_m'] * 1e3:+.1f} mm ahead of the ankles"
        )
    sole = s["sole"]
    lines += [
        f"  stand: torso origin {s['stand_torso_height_m'] * 1e3:.1f} mm above the floor",
        "",
        f"  feet: one box per sole, x {sole['x_m'][0] * 1e3:g} .. {sole['x_m'][1] * 1e3:g} mm, "
        f"y {sole['y_left_m'][0] * 1e3:g} .. {sole['y_left_m'][1] * 1e3:g} mm (left; right "
        f"mirrored) in the ankle frame, {sole['foot_height_m'] * 1e3:g} mm below it",
        f"  FSRs: {', '.join(sole['fsr'])}",
    ]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    summary = summarise()
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0
