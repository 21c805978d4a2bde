"""``--threads`` for the encoder / vwm / state commands.

Measured on the shared 2-core machine while another job held one core: the tiny vwm trained at 8.9 s/step
with torch's default 2 threads and at 0.47 s/step (batch 32) with 1 thread; oversubscribed intra-op threads
spin at every barrier. Use 1 whenever the other core is busy.
"""

from __future__ import annotations

THREADS_HELP = "torch CPU threads (default: torch's; 1 is much faster when another job uses the other core)"


def set_threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)
