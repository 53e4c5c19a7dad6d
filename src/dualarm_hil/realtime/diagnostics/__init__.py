"""Diagnostics of one machine's timing in a real-time run: deadlines, stalls, probes and the hints they give.

Nothing here is needed to run or to summarise a run; the launcher adds what it finds to ``timing``:

| module | what it owns |
|---|---|
| `deadlines` | the planner's SYNC and command deadlines, the worst JC loop, the loop targets (``timing.targets``) |
| `stalls` | the lateness traces read back; the machine's stalls; the targets judged outside them |
| `probe` | the probes of the host (a sleeper pinned per CPU above every loop); their holds (``timing.host_holds``) |
| `reports` | ``timing.stalls`` and ``timing.host_holds`` from one reading of the traces |
| `hints` | why the loop targets were missed, from all of the above (``run --realtime`` prints it) |
"""
