version: v1
lint:
  use:
    # STANDARD is buf's current name for the DEFAULT rule set.
    - STANDARD
  ignore:
    # The two google.rpc messages below restate Google's public wire contract for rich errors;
    # they follow Google's own layout, not ours.
    - google
breaking:
  use:
    - FILE
