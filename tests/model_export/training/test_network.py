import numpy as np
import onnxruntime as ort
import torch

from model_export.training.network import KnnNet, NetworkConfig, count_trainable_parameters
from model_export.training.onnx_export import export_encoder
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.neighbours import knn_batch


def test_network_has_the_papers_731927_parameters_with_55_classes():
    net = KnnNet(NetworkConfig(n_classes=55))
    assert count_trainable_parameters(net) == 731_927
    assert count_trainable_parameters(net.encoder) == 559_840


def _trained_looking_net(seed=0):
    torch.manual_seed(seed)
    net = KnnNet(NetworkConfig(n_classes=5))
    # Non-trivial BatchNorm statistics, so parity is tested on more than the identity.
    net.train()
    with torch.no_grad():
        pts = torch.randn(8, 256, 3)
        net(pts, torch.from_numpy(knn_batch(pts.numpy(), 8)))
    return net.eval()


def test_onnx_runtime_agrees_with_pytorch_on_random_clouds(tmp_path):
    net = _trained_looking_net()
    path = export_encoder(net.encoder, tmp_path / "encoder.onnx")
    rng = np.random.default_rng(0)
    for n in (1024, 300):
        pts = rng.uniform(-1, 1, size=(3, n, 3)).astype(np.float32)
        knn = knn_batch(pts, 8)
        onnx_out = OnnxEncoder(path, threads=1).features(pts, knn)
        with torch.no_grad():
            torch_out = net.encoder(torch.from_numpy(pts), torch.from_numpy(knn)).numpy()
        assert onnx_out.shape == (3, 512)
        np.testing.assert_allclose(onnx_out, torch_out, atol=1e-4, rtol=0)


def test_onnx_graph_has_the_contracted_inputs_and_dynamic_axes(tmp_path):
    path = export_encoder(_trained_looking_net().encoder, tmp_path / "encoder.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    ins = {i.name: i for i in sess.get_inputs()}
    assert ins["points"].type == "tensor(float)" and ins["knn"].type == "tensor(int64)"
    assert isinstance(ins["points"].shape[0], str) and isinstance(ins["points"].shape[1], str)
    assert [o.name for o in sess.get_outputs()] == ["feature"]


def test_encoder_is_invariant_to_the_order_of_points():
    net = _trained_looking_net()
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, size=(1, 512, 3)).astype(np.float32)
    perm = rng.permutation(512)
    with torch.no_grad():
        a = net.encoder(torch.from_numpy(pts), torch.from_numpy(knn_batch(pts, 8)))
        q = pts[:, perm]
        b = net.encoder(torch.from_numpy(q), torch.from_numpy(knn_batch(q, 8)))
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-5)
