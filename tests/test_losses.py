import math

import torch
from torch.nn import functional as F

from real_mini.data.taxonomy import IGNORE, UNKNOWN
from real_mini.training.losses import calibration_loss, closed_loss, oseg_loss, synthesis_loss


def test_synthesis_loss_is_ce_toward_unknown():
    logits = torch.tensor([[2.0, 0.0, 1.0], [0.0, 3.0, 0.0], [5.0, 5.0, 5.0]])
    mask = torch.tensor([True, False, True])
    expected = (-F.log_softmax(logits[0], 0)[0] - F.log_softmax(logits[2], 0)[0]) / 2
    assert torch.isclose(synthesis_loss(logits, mask), expected)
    assert synthesis_loss(logits, torch.zeros(3, dtype=torch.bool)) == 0


def test_calibration_removes_gt_and_pushes_unknown_second():
    # one point of class 2; logits [unk, c1, c2]
    logits = torch.tensor([[0.0, 1.0, 4.0]])
    target = torch.tensor([2])
    l_cal, l_ori, l_uk = calibration_loss(logits, target, lambda_cal=0.1)
    assert math.isclose(l_ori.item(), -F.log_softmax(logits[0], 0)[2].item(), rel_tol=1e-6)
    # with the GT logit removed only [unk, c1] remain: CE toward unk
    assert math.isclose(l_uk.item(), -F.log_softmax(torch.tensor([0.0, 1.0]), 0)[0].item(),
                        rel_tol=1e-6)
    assert math.isclose(l_cal.item(), l_ori.item() + 0.1 * l_uk.item(), rel_tol=1e-6)


def test_calibration_gradient_makes_unknown_the_runner_up():
    torch.manual_seed(0)
    logits = torch.randn(64, 6, requires_grad=True)
    target = torch.randint(1, 6, (64,))
    opt = torch.optim.SGD([logits], lr=1.0)
    for _ in range(300):
        opt.zero_grad()
        calibration_loss(logits, target, lambda_cal=0.5)[0].backward()
        opt.step()
    order = logits.detach().argsort(1, descending=True)
    assert torch.all(order[:, 0] == target)  # GT first
    assert torch.all(order[:, 1] == UNKNOWN)  # unknown second


def test_void_and_synthesized_points_are_left_out_of_calibration():
    logits = torch.randn(4, 5)
    target = torch.tensor([IGNORE, UNKNOWN, 3, 1])
    l_all = calibration_loss(logits, target)[0]
    l_two = calibration_loss(logits[2:], target[2:])[0]
    assert torch.isclose(l_all, l_two)
    syn = torch.tensor([False, True, False, False])
    total, parts = oseg_loss(logits, target, syn, lambda_cal=0.1, lambda_syn=2.0)
    assert math.isclose(total.item(), l_two.item() + 2.0 * synthesis_loss(logits, syn).item(),
                        rel_tol=1e-5)
    assert set(parts) == {"loss", "l_ori", "l_uk", "l_syn"}


def test_il_lovasz_term_scores_the_closed_set_columns_of_known_points():
    from real_mini.training.losses import lovasz_softmax

    torch.manual_seed(0)
    logits = torch.randn(6, 4, requires_grad=True)
    target = torch.tensor([IGNORE, UNKNOWN, 3, 1, 2, 1])
    syn = torch.tensor([False, True, False, False, False, False])
    plain, _ = oseg_loss(logits, target, syn)
    total, parts = oseg_loss(logits, target, syn, lovasz=0.5)
    # the unknown column is not a class of Eq. 14's prediction: left out, ids shifted by one
    known = torch.tensor([2, 3, 4, 5])
    lz = lovasz_softmax(F.softmax(logits[known, 1:], 1), target[known] - 1)
    assert math.isclose(parts["lovasz"], lz.item(), rel_tol=1e-6)
    assert math.isclose(total.item(), plain.item() + 0.5 * lz.item(), rel_tol=1e-5)
    total.backward()
    assert logits.grad[0].abs().sum() == 0  # void points take no part


def test_closed_loss_shifts_model_ids():
    logits = torch.tensor([[3.0, 0.0], [0.0, 3.0]])
    target = torch.tensor([1, IGNORE])
    loss, _ = closed_loss(logits, target)
    assert math.isclose(loss.item(), -F.log_softmax(logits[0], 0)[0].item(), rel_tol=1e-6)


def test_lovasz_softmax_on_hard_predictions_is_one_minus_iou():
    import numpy as np
    from sklearn.metrics import jaccard_score

    from real_mini.training.losses import lovasz_softmax

    rng = np.random.default_rng(0)
    target = rng.integers(0, 4, 300)
    pred = np.where(rng.random(300) < 0.7, target, rng.integers(0, 5, 300))
    probs = F.one_hot(torch.from_numpy(pred), 5).double()
    loss = lovasz_softmax(probs, torch.from_numpy(target))
    # classes present in the target only (class 4 is predicted but never the truth)
    iou = jaccard_score(target, pred, labels=[0, 1, 2, 3], average=None)
    assert math.isclose(loss.item(), float(np.mean(1 - iou)), rel_tol=1e-9)


def test_lovasz_softmax_ignores_void_and_is_differentiable():
    from real_mini.training.losses import lovasz_softmax

    logits = torch.randn(40, 3, requires_grad=True)
    target = torch.randint(0, 3, (40,))
    target[:5] = IGNORE
    loss = lovasz_softmax(F.softmax(logits, 1), target)
    loss.backward()
    assert 0 < loss.item() < 1 and logits.grad.abs().sum() > 0
    perfect = F.one_hot(target.clamp(min=0), 3).double()
    assert lovasz_softmax(perfect, target).item() == 0.0
    # the closed-set loss adds it on top of the CE when asked
    model_ids = torch.where(target == IGNORE, target, target + 1)  # closed column c = id c + 1
    total, parts = closed_loss(logits, model_ids, lovasz=1.0)
    assert math.isclose(parts["loss"], parts["ce"] + parts["lovasz"], rel_tol=1e-6)
    assert math.isclose(parts["lovasz"], loss.item(), rel_tol=1e-6)
