"""Errors that user-facing entries turn into one clear message and a non-zero exit."""


class DogmaBenchError(Exception):
    """Base class for errors caused by user input (files, recipes, arguments).

    The CLI prints ``error: <message>`` for these and exits with code 2, without a traceback.
    """


class RecipeError(DogmaBenchError, ValueError):
    """A data set recipe is malformed: unknown key, wrong type or impossible value."""
