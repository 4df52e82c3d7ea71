"""The exit statuses of `safechem-shield`, one list for every command and for `--help`."""

from __future__ import annotations

# the README's "Exit status" table says the same
EXIT_OK = 0
EXIT_CHECK_FAILED = 1  # plugins --check found a broken plugin or registration
EXIT_ERROR = 2  # a SafechemError, argparse's usage error, an unavailable command
EXIT_INCOMPLETE = 3  # some cells / sizes have no result; a rerun resumes
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention

EXIT_CODES = """\
exit status:
  0    success
  1    plugins --check: a plugin or a registration is broken
  2    an SDK error (bad input, config, file, plugin: one message saying the fix, no
       traceback), a usage error, or a command whose dependencies are not installed
  3    incomplete: some cells or sizes have no result (they are listed); rerun the same
       command to resume
  130  interrupted (Ctrl-C); bridge-listen stops on Ctrl-C and exits 0

logging: -q silences warnings (such as a backup command clamped into the envelope), -qq
errors too; -v shows info messages, -vv debug ones (every clamp, not only an episode's
first). Worker processes follow.
"""
