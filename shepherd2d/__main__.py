import sys

try:  # Ctrl-C during start-up (imports, compiling) is as clean as during a run
    from .cli import main

    code = main()
except KeyboardInterrupt:
    sys.stderr.write("interrupted\n")
    code = 130
sys.exit(code)
