"""``calib train``: learn a latent space from a meta-dataset and save it as a model directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from calib_cli.common import progress_bar, user_errors


@user_errors
def train(
    dataset_dir: Annotated[Path, typer.Argument(help="Dataset run directory written by `calib dataset`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Model directory to write (weights, model.json, manifest).")],
    kind: Annotated[str, typer.Option(help="Embedding: autoencoder, linear (x = A z + b, clipped), linear-sigmoid (the authors' bounded linear decoder) or pca.")] = "autoencoder",
    latent_dim: Annotated[int, typer.Option("--latent-dim", help="Dimension n_z of the latent box [0, 1]^n_z.")] = 3,
    lam: Annotated[float, typer.Option(help="Weight base lambda: a point of rank r weighs lambda^r (paper: 0.9 Rosenbrock, 0.5 MPC).")] = 0.9,
    epochs: Annotated[Optional[int], typer.Option(help="Most training epochs (the cosine schedule spans them). Default 1500.")] = None,
    batch_instances: Annotated[Optional[int], typer.Option(help="Instances per optimiser step; 0 = all in one batch. Default 64, as the authors.")] = None,
    lr: Annotated[Optional[float], typer.Option(help="Initial Adam learning rate. Default 5e-3 (authors: 1e-4).")] = None,
    lr_final: Annotated[Optional[float], typer.Option(help="Learning rate at the end of the cosine decay. Default 1e-5 (authors: 1e-6).")] = None,
    hidden: Annotated[Optional[str], typer.Option(help="Hidden widths of the encoder, comma-separated; the decoder mirrors them. Default 128,64.")] = None,
    patience: Annotated[Optional[int], typer.Option(help="Stop after this many epochs without improvement of the validation loss. Default 150.")] = None,
    val_fraction: Annotated[Optional[float], typer.Option(help="Share of instances held out for validation and early stopping. Default 0.2.")] = None,
    min_weight: Annotated[Optional[float], typer.Option(help="Leave out points whose weight lambda^rank is below this. Default 1e-4.")] = None,
    restarts: Annotated[Optional[int], typer.Option(help="Short independent starts; the best one is trained on. Default 4 (1: a single start).")] = None,
    threads: Annotated[Optional[int], typer.Option(help="Torch CPU threads while training. Default 1 (fastest for these small batches); 0: torch's default.")] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the weights, the instance split and the batch order.")] = 0,
    calibration: Annotated[Optional[list[str]], typer.Option("--calibration", help="Meta-GLIS setting stored with the model, key=value (repeatable): budget, n_initial, initial, delta, rbf_epsilon, transform, log_offset, seed, stages, ... calib calibrate and calib validate use them by default.")] = None,
    start_plants: Annotated[int, typer.Option("--start-plants", min=0, help="Selection plants on which the model chooses how Meta-GLIS starts (stored optima then a local search, or the latent search), each running both at the model's budget; 0: no choice, the latent search. Only with stages 'auto', the default.")] = 8,
    workers: Annotated[Optional[int], typer.Option(help="Local worker processes for the selection plants (default: all cores).")] = None,
) -> None:
    """Train an embedding (autoencoder, linear decoder or PCA) on the best points of a meta-dataset."""
    from calib.errors import ConfigError
    from calib.pipeline import train as train_model
    from calib.problems import parse_options

    values: dict = {"latent_dim": latent_dim, "lam": lam, "seed": seed}
    optional = {"epochs": epochs, "batch_instances": batch_instances, "lr": lr, "lr_final": lr_final,
                "patience": patience, "restarts": restarts, "val_fraction": val_fraction, "min_weight": min_weight, "threads": threads}
    if hidden is not None:
        try:
            optional["hidden"] = tuple(int(h) for h in hidden.split(",") if h.strip())
        except ValueError:
            raise ConfigError(f"--hidden must be comma-separated integers, got {hidden!r}") from None
    values.update({k: v for k, v in optional.items() if v is not None})
    if kind == "pca":
        ignored = sorted(set(values) - {"latent_dim", "lam", "seed", "val_fraction", "min_weight"})
        if ignored:
            raise ConfigError(f"options {ignored} do not apply to --kind pca")
    with progress_bar() as bar:
        task = bar.add_task(f"training {kind}", total=None, status="")
        start: list = []

        def on_epoch(epoch: int, total: int, train_loss: float, val_loss: float) -> None:
            bar.update(task, completed=epoch, total=total, status=f"train loss {train_loss:.3g} val {val_loss:.3g}")

        def on_start(done: int, total: int) -> None:
            if not start:
                start.append(bar.add_task("choosing the start: experiments", total=total, status=""))
            bar.update(start[0], completed=done, total=total)

        model = train_model(dataset_dir, out, kind=kind, settings=values, callback=on_epoch,
                            calibration=parse_options(calibration), start_plants=start_plants, workers=workers,
                            start_progress=on_start)
    emb, report = model.embedding, model.report
    line = f"{kind} n_z={emb.latent_dim}"
    if "final_train_loss" in report:
        line += (f": best epoch {report['best_epoch']} of {report['epochs_run']}, train loss {report['final_train_loss']:.4g}, "
                 f"val loss {report['final_val_loss']:.4g}")
    line += (f"; RMS reconstruction error on {report['evaluated_on']} optima {report['rms_best']:.4g} "
             f"({report['rms_best_normalised']:.2%} of range) -> {out}")
    typer.echo(line)
    from calib.start import start_line

    typer.echo(start_line(out))
