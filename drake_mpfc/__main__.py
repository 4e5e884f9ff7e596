"""``python -m drake_mpfc``: see `drake_mpfc.cli`."""

from drake_mpfc.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
