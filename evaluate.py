"""Evaluate a fall detector on real footage.

Evaluation arrives with a later issue; for now this entry point only says so.
"""
import sys

if __name__ == "__main__":
    print("evaluate.py: evaluation arrives with a later issue.", file=sys.stderr)
    raise SystemExit(0)
