"""The CoM reference starts where NAO's CoM is when it stands, and follows the human from there."""

import numpy as np
import pinocchio as pin

from nao_imitation_env.human.synth import generate
from nao_imitation_env.retarget import retarget_take
from nao_imitation_env.retarget.retargeter import STAND_COM_FORWARD_M
from nao_imitation_env.robot.model import NaoModel


def test_stand_com_forward_offset_is_the_models():
    nao = NaoModel.load()
    model, data = nao.pin_model, nao.pin_model.createData()
    q = nao.stand_q()
    pin.framesForwardKinematics(model, data, q)
    com = pin.centerOfMass(model, data, q)
    ankles = [data.oMf[nao.pin_frame_id(s)].translation for s in ("l_sole", "r_sole")]
    forward = com[0] - 0.5 * (ankles[0][0] + ankles[1][0])
    assert abs(forward - STAND_COM_FORWARD_M) < 2e-4


def test_com_reference_starts_at_the_robots_rest_and_moves_with_the_human():
    take = generate("bend_forward", 60.0)
    targets = [t for t in retarget_take(take) if t is not None]
    com = np.array([t.com_ref_support_m for t in targets])
    assert np.allclose(com[0], [STAND_COM_FORWARD_M, 0.0], atol=1e-9)
    human = np.array([t.human.com_support_m[0] for t in targets])
    # Forward motion of the human's CoM moves the reference forward, and back again.
    moved = np.argmax(np.abs(human - human[0]))
    assert np.sign(com[moved, 0] - com[0, 0]) == np.sign(human[moved] - human[0])
    assert abs(com[-1, 0] - com[0, 0]) < 0.005
