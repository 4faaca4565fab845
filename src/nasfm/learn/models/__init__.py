"""The learned models: naive baselines, linear / logistic regression and small MLPs.

One table (:data:`MODELS`) names the models of each kind; one table (:data:`ARCHITECTURES`) gives
the widths, activations and dropouts of every MLP (SPEC §6, §7, §9; the widths are derived from
the thesis's parameter counts):

==========  =========  ==============================  ==========  ========================
kind        name       layers                          activation  dropout (after hidden)
==========  =========  ==============================  ==========  ========================
policy      mlp3       in -> 18 -> 23 -> 3              tanh        0.1, 0.1
policy      mlp5       in -> 18 -> 23 -> 19 -> 15 -> 3  tanh        0.15, 0.1, 0.75, 0.5
policy      mlp3-wide  in -> 64 -> 64 -> 3              tanh        -
predictor   mlp3       10 -> 16 -> 23 -> 1              tanh        -
predictor   mlp5       10 -> 16 -> 23 -> 19 -> 15 -> 1  tanh        -
collision   mlp2       6 -> 30 -> 1 (sigmoid)           relu        -
collision   mlp3       6 -> 30 -> 15 -> 1 (sigmoid)     relu        -
==========  =========  ==============================  ==========  ========================

``mlp3-wide`` is beyond the thesis (its name says so): the 3-layer shape with 64 units per
hidden layer (5,251 parameters on the 13 vertical features, 5,379 on the 15 full ones, against
the 3-layer policy's 761 / 797) and no dropout. With DAgger's aggregated data, the thesis's
761 parameters underfit the expert: on 40 fresh D environments the DAgger policy of the
thesis's size touched a person in 12 (4 iterations) or 8 (8 iterations), the wide one in
3 or 1.

Outputs are linear for the regressors; the collision MLPs output a logit whose sigmoid is the
probability (the sigmoid is applied in :meth:`Model.predict_proba`, so that training uses the
numerically stable ``BCEWithLogitsLoss``; the parameter count is the same). ``naive`` predicts 0
in the targets' units (no acceleration, no movement) or always class 0; ``linear`` and
``logistic`` are fitted by scikit-learn (as in the thesis) and stored as plain coefficient arrays.

Every model works in standardised units inside (:class:`~nasfm.learn.datasets.Standardisation`
of its dataset's train split): :meth:`Model.predict` takes raw inputs (N, F) and returns raw
outputs (N, O), batched numpy in and out.

**Files.** A model is ONE ``.npz`` file named ``<kind>-<stage>-<model>.npz`` (e.g.
``policy-KL-mlp3.npz``): the weights as arrays (a torch ``state_dict`` tensor by tensor, or the
scikit-learn coefficients), the standardisation arrays, and a JSON document ``metadata`` (kind,
stage, model name, layout and feature names, architecture, parameter count, training config and
history, wall time, dataset hash, metrics, library versions). No pickle: it loads with
``allow_pickle=False``. :func:`load_model` raises :class:`ModelFileError` (``"<path>: <what>"``).

**A file is checked against where it is used.** Its name must agree with the kind and stage in
its metadata (``policy-AB-mlp3.npz`` holds an AB policy: a KL policy copied over it is refused),
and a caller states what it needs (``load_model(path, kind="collision")``, ``stage=``,
``layout=``): a file of another kind, stage or feature layout raises :class:`ModelMismatchError`
(a :class:`ModelFileError`) naming the file, what it holds and what was expected. Weights that are
not finite are refused too.
"""

from ...stages import model_filename, model_stem
from .architectures import (
    ARCHITECTURES,
    FORMAT,
    FORMAT_VERSION,
    MLP,
    MODELS,
    Architecture,
    LayoutMismatchError,
    ModelFileError,
    ModelMismatchError,
    ModelName,
)
from .files import load_model, save_model
from .model import Model, check_layout, make_model

__all__ = [
    "ARCHITECTURES",
    "FORMAT",
    "FORMAT_VERSION",
    "MODELS",
    "Architecture",
    "LayoutMismatchError",
    "MLP",
    "Model",
    "ModelFileError",
    "ModelMismatchError",
    "ModelName",
    "check_layout",
    "load_model",
    "make_model",
    "model_filename",
    "model_stem",
    "save_model",
]
