import os
import signal

# Headless rendering for the simulator tests; set before mujoco is imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")


# The Ctrl-C tests deliver SIGINT to this process and to subprocesses. A runner that starts the suite in the
# background (nohup, `cmd &` in a script) hands SIGINT over ignored, and an ignored disposition survives into every
# subprocess, where Python then installs no KeyboardInterrupt handler: give it back its default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
