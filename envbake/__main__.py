"""The `envbake` command (and `python -m envbake`): cli.run, once the input's decode has started.

`envbake cubemap IN` and `envbake prefilter IN` read an HDRI first, and the decode needs nothing of
the command line's set-up (click, the option tables: 0.03 s), so it starts before that, on a thread
(hdri.read_early); read_hdri takes what it decoded, or finds and reports any problem itself.
"""

import os
import signal
import sys

READS_FIRST = ("cubemap", "prefilter")  # commands whose first argument is an HDRI


def _stop_at_once(signum, frame) -> None:
    # nothing is written yet; cli.run puts the handler that cleans up in place
    os.write(2, f"envbake: interrupted; nothing was written ({signal.Signals(signum).name})\n".encode())
    os._exit(128 + signum)


def run() -> None:
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _stop_at_once)
    args = sys.argv[1:]
    if len(args) >= 2 and args[0] in READS_FIRST and not args[1].startswith("-"):
        from pathlib import Path

        from .hdri import read_early

        read_early(Path(args[1]))
    from .cli import run as cli_run

    cli_run()


if __name__ == "__main__":
    run()
