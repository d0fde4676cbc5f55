"""`python -m stampgen`: the `stampgen` command line, for where the script is not on PATH."""

from stampgen.cli import main

if __name__ == "__main__":
    main(prog_name="stampgen")
