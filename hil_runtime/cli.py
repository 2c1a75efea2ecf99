"""`hil` command line (placeholder until the sub-commands land)."""
def main(argv=None):
    print("hil: under construction")
    return 0
