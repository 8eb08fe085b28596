"""
``revealnet replay SCAN.sens --scan2cad full_annotations.json``: the detections against the
scan's Scan2CAD boxes.

Scan2CAD aligns a ShapeNet model to each object of a ScanNet scan (``trs``) and gives its
bounding box in CAD coordinates (``center`` +- ``bbox`` half extents). The ground-truth box of an
object is the axis-aligned box of those eight corners mapped into the scan (``T_world_cad``,
:mod:`revealnet_core.data.scannet`), for the models of the eight classes. No CAD mesh is needed,
so the report compares boxes only (completion IoU needs the ShapeNet meshes: ``scene_from_scannet``
and ``revealnet evaluate``).

Like the demo's report (``revealnet_ros.demo``), each detection is listed with the box it
overlaps most (its class and the box IoU); the summary matches detections to ground-truth boxes
one to one, by descending score, same class only, at IoU 0.25 and 0.5 (precision and recall at
each). Written as ``scan2cad_report.json`` and ``scan2cad_report.md`` in the replay's folder.
"""

import json
import os

import numpy as np

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.io.atomic import atomic_write

IOU_THRESHOLDS = (0.25, 0.5)


def load_scan(path: str, scan_id: str):
    """The :class:`~revealnet_core.data.scannet.Scan2CADScan` ``scan_id`` of ``path``."""
    from revealnet_core.data.scannet import read_scan2cad_annotations

    scans = read_scan2cad_annotations(path)
    if scan_id not in scans:
        some = ', '.join(sorted(scans)[:5]) + (', ...' if len(scans) > 5 else '')
        raise ValueError(
            f'{path}: no scan {scan_id!r} among its {len(scans)} scans ({some}); give the id '
            'with --scan-id'
        )
    scan = scans[scan_id]
    scan.source = os.path.abspath(path)
    return scan


def ground_truth_boxes(scan) -> list[dict]:
    """The scan's objects of the eight classes: class id and world box ``(6,)`` (min, max)."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    boxes = []
    for index, model in enumerate(scan.models):
        if model.class_id is None:
            continue
        corners = model.center[None, :] + signs * np.abs(model.bbox)[None, :]
        T = scan.T_world_cad(model)
        world = corners @ T[:3, :3].T + T[:3, 3]
        boxes.append(
            {
                'index': index,  # in the scan's aligned_models
                'class_id': int(model.class_id),
                'box_m': np.concatenate([world.min(0), world.max(0)]),
                'id_cad': model.id_cad,
            }
        )
    return boxes


def _matches(iou: np.ndarray, scores, det_classes, gt_classes, threshold: float) -> int:
    """One-to-one matches, detections by descending score, same class, IoU >= threshold."""
    taken = set()
    for i in np.argsort(-np.asarray(scores, np.float64), kind='stable'):
        best, best_iou = None, threshold
        for j in range(iou.shape[1]):
            if j not in taken and gt_classes[j] == det_classes[i] and iou[i, j] >= best_iou:
                best, best_iou = j, iou[i, j]
        if best is not None:
            taken.add(best)
    return len(taken)


def compare_with_scan2cad(objects, scan) -> dict:
    """The report (module docstring): ``detections``, ``missed``, ``ground_truth``, ``summary``."""
    from revealnet_core.evaluation.metrics import box_iou_m

    gt = ground_truth_boxes(scan)
    det_boxes = np.array(
        [np.concatenate([o.box_min_m, o.box_max_m]) for o in objects], np.float64
    ).reshape(-1, 6)
    gt_boxes = np.array([g['box_m'] for g in gt], np.float64).reshape(-1, 6)
    iou = box_iou_m(det_boxes, gt_boxes)
    detections, overlapped = [], set()
    for i, obj in enumerate(objects):
        row = {
            'id': int(obj.id),
            'class': obj.class_name,
            'score': round(float(obj.score), 3),
            'observed_fraction': round(float(obj.observed_fraction), 3),
            'gt_class': None,
            'gt_index': None,
            'box_iou': 0.0,
        }
        if len(gt):
            j = int(np.argmax(iou[i]))
            if iou[i, j] > 0:
                overlapped.add(j)
                row.update(
                    gt_class=CLASS_NAMES[gt[j]['class_id']],
                    gt_index=gt[j]['index'],
                    box_iou=round(float(iou[i, j]), 3),
                )
        detections.append(row)
    ground_truth = [
        {
            'index': g['index'],
            'class': CLASS_NAMES[g['class_id']],
            'id_cad': g['id_cad'],
            'box_m': [round(float(v), 3) for v in g['box_m']],
        }
        for g in gt
    ]
    summary = {'ground_truth_objects': len(gt), 'detections': len(objects)}
    scores = [o.score for o in objects]
    det_classes = [o.class_id for o in objects]
    gt_classes = [g['class_id'] for g in gt]
    for threshold in IOU_THRESHOLDS:
        n = _matches(iou, scores, det_classes, gt_classes, threshold)
        summary[f'matched@{threshold}'] = n
        summary[f'precision@{threshold}'] = round(n / len(objects), 3) if objects else None
        summary[f'recall@{threshold}'] = round(n / len(gt), 3) if gt else None
    return {
        'file': getattr(scan, 'source', None),
        'scan': scan.id_scan,
        'summary': summary,
        'detections': detections,
        'missed': [g for j, g in enumerate(ground_truth) if j not in overlapped],
        'ground_truth': ground_truth,
    }


def report_table(report: dict) -> str:
    """Markdown: the summary line, then each detection and each ground-truth box it missed."""
    s = report['summary']
    lines = [
        f'{s["ground_truth_objects"]} Scan2CAD objects of the eight classes, '
        f'{s["detections"]} detections; matched (same class, one to one): '
        + ', '.join(f'{s[f"matched@{t}"]} at box IoU {t}' + _rates(s, t) for t in IOU_THRESHOLDS)
        + '.',
        '',
        '| id | class | score | Scan2CAD class | box IoU | observed |',
        '|---:|---|---:|---|---:|---:|',
    ]
    for d in report['detections']:
        wrong = '' if d['gt_class'] in (None, d['class']) else ' (wrong class)'
        lines.append(
            f'| {d["id"]} | {d["class"]} | {d["score"]:.2f} | {d["gt_class"] or "-"}{wrong} | '
            f'{d["box_iou"]:.2f} | {d["observed_fraction"]:.2f} |'
        )
    for m in report['missed']:
        lines.append(f'| - | (missed) | - | {m["class"]} | - | - |')
    return '\n'.join(lines)


def _rates(summary: dict, threshold: float) -> str:
    p, r = summary[f'precision@{threshold}'], summary[f'recall@{threshold}']
    if p is None or r is None:
        return ''
    return f' (precision {p:.2f}, recall {r:.2f})'


def write_report(folder: str, report: dict) -> None:
    """``scan2cad_report.json`` and ``scan2cad_report.md`` in ``folder`` (atomic writes)."""
    with atomic_write(os.path.join(folder, 'scan2cad_report.json'), 'w') as f:
        json.dump(report, f, indent=2)
    with atomic_write(os.path.join(folder, 'scan2cad_report.md'), 'w') as f:
        f.write(f'# RevealNet on {report["scan"]} against Scan2CAD\n\n{report_table(report)}\n')
