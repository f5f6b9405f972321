import sys

try:  # Ctrl-C during start-up (imports, compiling) is as clean as during a run
    from .cli import main

    code = main()
except KeyboardInterrupt:
    sys.stderr.write("interrupted\n")
    exec("")  # what cli.common.forget_unhandled_interrupt does, without importing anything
    code = 130
sys.exit(code)
