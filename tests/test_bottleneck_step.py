"""The bottleneck's shared-forward training step gives each network the gradient of its own step
of the paper's alternation, as two separate passes compute them."""

from __future__ import annotations

import pytest
import torch

from strasnet.robot.config import default_robot
from strasnet.models.bottleneck import scale_grad
from strasnet.tasks.bottleneck import BottleneckTask, scaled_lr
from strasnet.tasks.inpaint import InpaintTask


def test_scale_grad_is_identity_forward_and_scales_backward():
    x = torch.randn(5, requires_grad=True)
    y = scale_grad(x, 0.25)
    assert torch.equal(y, x)
    (3 * y).sum().backward()
    assert torch.allclose(x.grad, torch.full((5,), 0.75))


def tiny_task_and_batch(tmp_path, **options):
    """A float64 BottleneckTask at 32 x 40 (a fresh inpainter as its frozen beta) in train mode,
    ``options`` its own, and one batch of 4 random frames: (task, batch, ks_norm)."""
    torch.manual_seed(0)
    robot = default_robot().to_dict()
    inpaint = InpaintTask(robot, (32, 40), base=8, depth=2, w_perceptual=0.0)
    torch.save({"hyper_parameters": dict(inpaint.hparams), "state_dict": inpaint.state_dict(),
                "strasnet": inpaint.describe()}, tmp_path / "i.ckpt")
    task = BottleneckTask(robot, (32, 40), inpaint_ckpt=str(tmp_path / "i.ckpt"),
                          regressor={"backbone": "resnet18", "cut": "layer1", "head_channels": 8, "head_hidden": [8, 8]},
                          decoder_base=4, decoder_depth=2, **options)
    task.setup("fit")  # reads the frozen backgroundizer
    task.train()
    task.double()
    ks_norm = torch.rand(4, 6, dtype=torch.float64)
    batch = {"image": torch.rand(4, 3, 32, 40, dtype=torch.float64), "ks_norm": ks_norm,
             "ks": task.robot.joints.denormalise(ks_norm)}
    return task, batch, ks_norm


@pytest.mark.parametrize("alpha_r", [0.015, 0.0])
def test_shared_step_gradients_equal_the_two_separate_steps(tmp_path, alpha_r):
    task, batch, ks_norm = tiny_task_and_batch(tmp_path, alpha_r=alpha_r)
    model = task.model
    psi, phi = list(model.psi.parameters()), list(model.phi.parameters())

    # The paper's two steps, each on its own pass: psi through a frozen phi, phi on detached masks.
    x_b = model.backgroundize(batch["image"], batch["ks"])
    k_hat = model.psi(batch["image"])
    m_hat = model.rho(k_hat)
    x_hat = model.phi(m_hat, x_b)
    loss_psi = task.hparams.alpha_a * task.loss_a(k_hat, ks_norm) + alpha_r * task.loss_r(x_hat, batch["image"])
    ref_psi = torch.autograd.grad(loss_psi, psi)
    ref_phi = torch.autograd.grad(task.loss_r(model.phi(m_hat.detach(), x_b), batch["image"]), phi)

    l_a, l_r, shared_loss_psi, loss_both = task.step_losses(batch)
    assert torch.allclose(shared_loss_psi, loss_psi)
    loss_both.backward()
    for p, ref in zip(psi, ref_psi):
        assert torch.allclose(p.grad, ref, rtol=1e-6, atol=1e-10)
    for p, ref in zip(phi, ref_phi):
        assert torch.allclose(p.grad, ref, rtol=1e-6, atol=1e-10)
    assert any(r.abs().sum() > 0 for r in ref_phi)


def fake_trainer(done: int):
    """What the task reads of a trainer: the fit's completed training batches."""
    from types import SimpleNamespace

    return SimpleNamespace(fit_loop=SimpleNamespace(epoch_loop=SimpleNamespace(
        batch_progress=SimpleNamespace(total=SimpleNamespace(completed=done)))))


def test_psi_lr_warmup_rises_linearly_and_scales_adams_first_step(tmp_path):
    """stage.task.lr_warmup_steps: psi's rate is (b + 1) / n of the schedule's at batch b, then all
    of it; a scaled Adam step moves the weights by that share of the full step (Adam's first step
    is lr * g / |g|) and leaves the schedule's rate as it was."""
    task, batch, _ = tiny_task_and_batch(tmp_path, lr_warmup_steps=4)
    assert task.psi_lr_scale() == 1.0  # outside a trainer
    scales = []
    for done in (0, 1, 3, 10):
        task._trainer = fake_trainer(done)
        scales.append(task.psi_lr_scale())
    task._trainer = None
    assert scales == [0.25, 0.5, 1.0, 1.0]

    def first_step(scale: float) -> list[torch.Tensor]:
        psi = task.model.psi
        before = [p.detach().clone() for p in psi.parameters()]
        opt = torch.optim.Adam(psi.parameters(), lr=1e-3)
        task.zero_grad(set_to_none=True)
        task.step_losses(batch)[2].backward()
        with scaled_lr(opt, scale):
            opt.step()
        assert opt.param_groups[0]["lr"] == 1e-3  # restored for the schedule
        moved = [p.detach() - b for p, b in zip(psi.parameters(), before)]
        with torch.no_grad():
            for p, b in zip(psi.parameters(), before):
                p.copy_(b)
        return moved

    full, quarter = first_step(1.0), first_step(0.25)
    assert sum(m.abs().sum() for m in full) > 0
    for f, q in zip(full, quarter):
        assert torch.allclose(q, 0.25 * f, rtol=1e-9, atol=1e-15)


def test_phi_warmup_keeps_l_r_from_psi_for_its_steps_only(tmp_path):
    """stage.task.phi_warmup_steps: while the fit's completed batches are fewer, psi's gradient is
    that of alpha_a L_a alone (the alpha_r = 0 step) and phi's is unchanged; from then on, the
    paper's step."""
    task, batch, ks_norm = tiny_task_and_batch(tmp_path, alpha_r=0.5, phi_warmup_steps=3)
    model = task.model
    psi, phi = list(model.psi.parameters()), list(model.phi.parameters())
    k_hat = model.psi(batch["image"])
    ref_a = torch.autograd.grad(task.hparams.alpha_a * task.loss_a(k_hat, ks_norm), psi)

    def grads(done: int):
        task._trainer = fake_trainer(done)
        task.zero_grad(set_to_none=True)
        task.step_losses(batch)[3].backward()
        return [p.grad.clone() for p in psi], [p.grad.clone() for p in phi]

    warm_psi, warm_phi = grads(2)
    for g, ref in zip(warm_psi, ref_a):
        assert torch.allclose(g, ref, rtol=1e-6, atol=1e-10)
    after_psi, after_phi = grads(3)
    assert any(not torch.allclose(g, ref, rtol=1e-3, atol=1e-8) for g, ref in zip(after_psi, ref_a))
    for g, ref in zip(warm_phi, after_phi):  # phi learns L_r during the warm-up as after it
        assert torch.allclose(g, ref, rtol=1e-6, atol=1e-10)
    task._trainer = None
