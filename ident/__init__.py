"""On-line DDS modelling: all ARX(n, n-1) orders at once, order selection, supervision.

Public API::

    from cmmvib.ident import OnlineIdentifier, IdentifierSettings
    identifier = OnlineIdentifier(IdentifierSettings())
    step = identifier.update(y, u_previous)   # once per sample
    step.order, step.a, step.b, step.models, step.residual, step.frozen, step.events

Sign convention: y(t) = a_1 y(t-1) + ... + a_n y(t-n) + b_1 u(t-1) + ... + b_n u(t-n) + e(t).
"""

from cmmvib.ident.online import OnlineIdentifier
from cmmvib.ident.results import ARXModel, EVENT_KINDS, IdentificationEvent, IdentificationStep
from cmmvib.ident.settings import DEFAULT_SETTINGS, IdentifierSettings

__all__ = [
    "OnlineIdentifier",
    "IdentifierSettings",
    "DEFAULT_SETTINGS",
    "ARXModel",
    "IdentificationEvent",
    "IdentificationStep",
    "EVENT_KINDS",
]
