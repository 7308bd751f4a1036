"""The stand-in NAO: ALMotion and ALMemory over real libqi, MuJoCo behind them.

A robot, not a client: nothing here imports the controller, the evaluation, the environments, the
real-time loop or the policies. ``nao-imitate standin`` serves it (:mod:`.server`); the robot
transport (:mod:`nao_imitation_env.transport.naoqi`) drives it exactly as it drives a NAO.
"""
