version: v1
lint:
  use:
    - DEFAULT
  ignore:
    # The two google.rpc messages below restate Google's public wire contract for rich errors;
    # they follow Google's own layout, not ours.
    - google
breaking:
  use:
    - FILE
