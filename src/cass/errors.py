"""Exceptions for bad user input. The CLI prints these as one line, without a traceback."""


class InputError(ValueError):
    """A file, key, argument or value given to cass is not what was expected.

    The message always names the offending file/key/argument and what was expected.
    """


def check_known_keys(section: str, d: dict, cls: type) -> None:
    """Refuse keys of a config mapping that the dataclass ``cls`` has no field for.

    Raises:
        InputError: ``"<section>: unknown key(s) [...]; expected some of [...]"``.
    """
    from dataclasses import fields

    known = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise InputError(f"{section}: unknown key(s) {unknown}; expected some of {sorted(known)}")


class WorkerError(RuntimeError):
    """The worker processes of a parallel job died; the message says why and what to do."""
