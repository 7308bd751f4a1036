"""Real time: the controller loop against the wall clock, fed by the live MVN stream.

:mod:`.scheduler` paces ticks on ``time.monotonic``; :mod:`.live_source` turns the UDP listener
into the newest pose per tick; :mod:`.loop` is the tick itself (state in, frame, controller,
command out) with the stream watchdog and the safe stop; :mod:`.recording` keeps a session.
The same loop drives any :class:`~nao_imitation_env.transport.base.Transport`.
"""
