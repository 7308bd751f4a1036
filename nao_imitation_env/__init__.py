"""nao-imitation: real-time imitation of human motion by the NAO V5 humanoid, with balance.

Importing the package registers the Gymnasium environment ``NaoImitation-v0`` (an entry-point
string only: MuJoCo, pinocchio and the controller load when ``gymnasium.make`` builds one), and
loads libqi (``qi``, if installed) before anything loads pinocchio: see
:mod:`nao_imitation_env.robot.libqi`.
"""

__version__ = "0.1.0"

from nao_imitation_env.robot.libqi import load_before_pinocchio  # noqa: E402

load_before_pinocchio()

from nao_imitation_env.envs import ENV_ID  # noqa: E402  (registers NaoImitation-v0)

__all__ = ["ENV_ID", "__version__"]
