"""The six navigation actions, in the order every model's actor head uses."""

ACTIONS: tuple[str, ...] = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Done")
MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, LOOK_UP, LOOK_DOWN, DONE = range(6)
NUM_ACTIONS = len(ACTIONS)
NO_ACTION = NUM_ACTIONS  # the "previous action" index at an episode's first step
