//! The metric-bins head of ZoeDepth (Bhat et al. 2023, <https://arxiv.org/abs/2302.12288>):
//! a seed bin regressor on the bottleneck, projectors + attractor layers refining the (softplus,
//! unbounded) bin centres stage by stage, and the conditional log-binomial distribution over the
//! bins whose expectation is the depth. With several `bin_configurations` a patch transformer and
//! an MLP classifier (the router) pick one head for the whole batch.
//!
//! Weight names below `metric_head.` (several heads): `conv2`, `patch_transformer.*`,
//! `mlp_classifier.{linear1,linear2}`, `seed_bin_regressors.NAME`, `seed_projector`,
//! `projectors.N`, `attractors.NAME.N`, `conditional_log_binomial.NAME.mlp.{0,2}`; one head:
//! `seed_bin_regressor`, `attractors.N`, `conditional_log_binomial.mlp.{0,2}`.

use candle_core::{DType, Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::{BinConfiguration, RouterDims, ZoeDepthConfig};
use super::layers::{attention, linear, resize_like, softplus, Conv2d};
use crate::models::siglip::LayerNorm;
use crate::ops::OpsMode;

/// `conv1 -> relu -> conv2` (1x1): the seed projector and the per-stage projectors.
#[derive(Debug, Clone)]
struct Projector {
    conv1: Conv2d,
    conv2: Conv2d,
}

impl Projector {
    fn new(cin: usize, cout: usize, mlp: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv1: Conv2d::pointwise(cin, mlp, vb.pp("conv1"))?,
            conv2: Conv2d::pointwise(mlp, cout, vb.pp("conv2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv2.forward(&self.conv1.forward(x)?.relu()?)
    }
}

/// `ZoeDepthAttractorLayerUnnormed`: softplus attractor points pull the bin centres by
/// `dx / (1 + 300 dx^2)`, averaged (or summed) over the attractors.
#[derive(Debug, Clone)]
struct Attractor {
    mlp: Projector,
    mean: bool,
}

impl Attractor {
    fn forward(&self, x: &Tensor, prev_bin: &Tensor, prev_embedding: &Tensor) -> Result<Tensor> {
        let x = (x + resize_like(prev_embedding, x)?)?;
        let a = softplus(&self.mlp.forward(&x)?)?;
        let c = resize_like(prev_bin, &a)?;
        attract(&a, &c, self.mean)
    }
}

/// Host values of a tensor in f32.
fn host(t: &Tensor) -> Result<Vec<f32>> {
    t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()
}

/// `c + agg_i inv(a_i - c)` with `inv(dx) = dx / (1 + 300 dx^2)`, for attractors `a`
/// `[B, nA, H, W]` and centres `c` `[B, K, H, W]`, accumulated over `i` in HF's order.
fn attract(a: &Tensor, c: &Tensor, mean: bool) -> Result<Tensor> {
    if !c.device().is_cpu() {
        return attract_tensor(a, c, mean);
    }
    let (b, na, h, w) = a.dims4()?;
    let (_, k, _, _) = c.dims4()?;
    let (av, cv) = (host(a)?, host(c)?);
    let hw = h * w;
    let mut out = vec![0f32; b * k * hw];
    #[allow(clippy::cast_precision_loss)]
    let n = na as f32;
    for bi in 0..b {
        let ab = &av[bi * na * hw..(bi + 1) * na * hw];
        for ki in 0..k {
            let off = (bi * k + ki) * hw;
            let cc = &cv[off..off + hw];
            let o = &mut out[off..off + hw];
            for i in 0..na {
                let ai = &ab[i * hw..(i + 1) * hw];
                for ((d, &x), &y) in o.iter_mut().zip(ai).zip(cc) {
                    let dx = x - y;
                    *d += dx / (1.0 + 300.0 * (dx * dx));
                }
            }
            for (d, &y) in o.iter_mut().zip(cc) {
                let delta = if mean { *d / n } else { *d };
                *d = y + delta;
            }
        }
    }
    Tensor::from_vec(out, (b, k, h, w), c.device())?.to_dtype(c.dtype())
}

/// [`attract`] in tensor ops on the inputs' device (f32), `[B, K, nA, H, W]` in between.
fn attract_tensor(a: &Tensor, c: &Tensor, mean: bool) -> Result<Tensor> {
    let na = a.dim(1)?;
    let (a32, c32) = (a.to_dtype(DType::F32)?, c.to_dtype(DType::F32)?);
    let dx = a32.unsqueeze(1)?.broadcast_sub(&c32.unsqueeze(2)?)?;
    let inv = (&dx / ((dx.sqr()? * 300.0)? + 1.0)?)?;
    let mut delta = inv.sum(2)?;
    if mean {
        #[allow(clippy::cast_precision_loss)]
        let n = na as f64;
        delta = (delta / n)?;
    }
    (c32 + delta)?.to_dtype(c.dtype())
}

/// `ZoeDepthConditionalLogBinomialSoftmax`.
#[derive(Debug, Clone)]
struct ConditionalLogBinomial {
    conv_a: Conv2d,
    conv_b: Conv2d,
    dist: LogBinomial,
}

/// The log-binomial distribution over K bins with a temperature.
#[derive(Debug, Clone)]
struct LogBinomial {
    /// `log_binom(K-1, k)`.
    lb: Vec<f32>,
    /// `k`.
    ks: Vec<f32>,
    /// `K-1-k`.
    rest: Vec<f32>,
    min_temp: f64,
    max_temp: f64,
}

/// `log(nCk)` by Stirling as HF computes it (`eps = 1e-7`), in f32.
fn log_binom(n: f32, k: f32) -> f32 {
    let eps = 1e-7f32;
    let (n, k) = (n + eps, k + eps);
    n * n.ln() - k * k.ln() - (n - k) * (n - k + eps).ln()
}

impl ConditionalLogBinomial {
    fn new(
        cfg: &ZoeDepthConfig,
        cin: usize,
        cond: usize,
        n_classes: usize,
        bottleneck_factor: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let bottleneck = (cin + cond) / bottleneck_factor;
        let mlp = vb.pp("mlp");
        Ok(Self {
            conv_a: Conv2d::pointwise(cin + cond, bottleneck, mlp.pp(0))?,
            conv_b: Conv2d::pointwise(bottleneck, 4, mlp.pp(2))?,
            dist: LogBinomial::new(n_classes, cfg.min_temp, cfg.max_temp),
        })
    }

    /// -> the depth `[B, 1, H, W]`: the expectation of `centres` `[B, K, H, W]` under the
    /// log-binomial distribution, fused per pixel (HF's order of operations).
    fn expected_depth(&self, main: &Tensor, cond: &Tensor, centres: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[main, cond], 1)?;
        let pt = softplus(
            &self
                .conv_b
                .forward(&crate::vmath::gelu_erf(&self.conv_a.forward(&x)?)?)?,
        )?;
        if pt.device().is_cpu() {
            self.dist.expectation_host(&pt, centres)
        } else {
            self.dist.expectation(&pt, centres)
        }
    }
}

impl LogBinomial {
    fn new(n_classes: usize, min_temp: f64, max_temp: f64) -> Self {
        #[allow(clippy::cast_precision_loss)]
        let km1 = (n_classes - 1) as f32;
        #[allow(clippy::cast_precision_loss)]
        let ks: Vec<f32> = (0..n_classes).map(|k| k as f32).collect();
        Self {
            lb: ks.iter().map(|&k| log_binom(km1, k)).collect(),
            rest: ks.iter().map(|&k| km1 - k).collect(),
            ks,
            min_temp,
            max_temp,
        }
    }

    /// The expectation of `centres` `[B, K, H, W]` under the distribution whose parameters are
    /// the softplus outputs `pt` `[B, 4, H, W]`, fused per pixel on the host (HF's order of
    /// operations).
    fn expectation_host(&self, pt: &Tensor, centres: &Tensor) -> Result<Tensor> {
        let (b, _, h, w) = pt.dims4()?;
        let k = self.lb.len();
        let (ptv, cv) = (host(pt)?, host(centres)?);
        let hw = h * w;
        let eps = 1e-4f32;
        #[allow(clippy::cast_possible_truncation)]
        let (tmin, tmax) = (self.min_temp as f32, self.max_temp as f32);
        let mut out = vec![0f32; b * hw];
        let mut y = vec![0f32; k];
        for bi in 0..b {
            let pb = &ptv[bi * 4 * hw..(bi + 1) * 4 * hw];
            let cb = &cv[bi * k * hw..(bi + 1) * k * hw];
            for j in 0..hw {
                let (p0, p1) = (pb[j] + eps, pb[hw + j] + eps);
                let p = p0 / (p0 + p1);
                let (t0, t1) = (pb[2 * hw + j] + eps, pb[3 * hw + j] + eps);
                let t = (tmax - tmin) * (t0 / (t0 + t1)) + tmin;
                let lq = (1.0 - p).clamp(eps, 1.0).ln();
                let lp = p.clamp(eps, 1.0).ln();
                let mut max = f32::NEG_INFINITY;
                for (ki, yk) in y.iter_mut().enumerate() {
                    let v = (self.lb[ki] + self.ks[ki] * lp + self.rest[ki] * lq) / t;
                    *yk = v;
                    max = max.max(v);
                }
                let mut sum = 0f32;
                for yk in &mut y {
                    *yk = (*yk - max).exp();
                    sum += *yk;
                }
                let mut d = 0f32;
                for (ki, yk) in y.iter().enumerate() {
                    d += (yk / sum) * cb[ki * hw + j];
                }
                out[bi * hw + j] = d;
            }
        }
        Tensor::from_vec(out, (b, 1, h, w), centres.device())?.to_dtype(centres.dtype())
    }

    /// [`Self::expectation_host`] in tensor ops on the inputs' device (f32).
    fn expectation(&self, pt: &Tensor, centres: &Tensor) -> Result<Tensor> {
        let eps = 1e-4;
        let dev = pt.device();
        let pt = (pt.to_dtype(DType::F32)? + eps)?;
        let ch = |i: usize| pt.narrow(1, i, 1);
        let (p0, p1, t0, t1) = (ch(0)?, ch(1)?, ch(2)?, ch(3)?);
        let p = (&p0 / (&p0 + &p1)?)?;
        let t = (((&t0 / (&t0 + &t1)?)? * (self.max_temp - self.min_temp))? + self.min_temp)?;
        let lq = p.affine(-1.0, 1.0)?.clamp(eps, 1.0)?.log()?;
        let lp = p.clamp(eps, 1.0)?.log()?;
        let k = self.lb.len();
        let col = |v: &[f32]| Tensor::from_slice(v, (1, k, 1, 1), dev);
        let y = col(&self.lb)?
            .broadcast_add(&col(&self.ks)?.broadcast_mul(&lp)?)?
            .broadcast_add(&col(&self.rest)?.broadcast_mul(&lq)?)?
            .broadcast_div(&t)?;
        let prob = candle_nn::ops::softmax(&y, 1)?;
        (prob * centres.to_dtype(DType::F32)?)?
            .sum_keepdim(1)?
            .to_dtype(centres.dtype())
    }
}

/// One bin configuration's regressor, attractors and output distribution.
#[derive(Debug, Clone)]
struct BinHead {
    seed: Projector,
    attractors: Vec<Attractor>,
    conditional_log_binomial: ConditionalLogBinomial,
}

/// `ZoeDepthTransformerEncoderLayer` (post-norm, ReLU).
#[derive(Debug, Clone)]
struct RouterLayer {
    query: candle_nn::Linear,
    key: candle_nn::Linear,
    value: candle_nn::Linear,
    out_proj: candle_nn::Linear,
    linear1: candle_nn::Linear,
    linear2: candle_nn::Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
    heads: usize,
}

impl RouterLayer {
    fn new(d: &RouterDims, vb: VarBuilder) -> Result<Self> {
        let h = d.hidden;
        let a = vb.pp("self_attn");
        Ok(Self {
            query: linear(h, h, true, a.pp("query"))?,
            key: linear(h, h, true, a.pp("key"))?,
            value: linear(h, h, true, a.pp("value"))?,
            out_proj: linear(h, h, true, a.pp("out_proj"))?,
            linear1: linear(h, d.intermediate, true, vb.pp("linear1"))?,
            linear2: linear(d.intermediate, h, true, vb.pp("linear2"))?,
            norm1: LayerNorm::new(h, 1e-5, OpsMode::Fused, vb.pp("norm1"))?,
            norm2: LayerNorm::new(h, 1e-5, OpsMode::Fused, vb.pp("norm2"))?,
            heads: d.heads,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let q = self.query.forward(x)?;
        let k = self.key.forward(x)?;
        let v = self.value.forward(x)?;
        let a = self
            .out_proj
            .forward(&attention(&q, &k, &v, self.heads, None)?)?;
        let x = self.norm1.forward(&(x + a)?)?;
        let m = self.linear2.forward(&self.linear1.forward(&x)?.relu()?)?;
        self.norm2.forward(&(x + m)?)
    }
}

/// The router: `patch_transformer` + `mlp_classifier`.
#[derive(Debug, Clone)]
struct Router {
    embedding: Conv2d,
    layers: Vec<RouterLayer>,
    linear1: candle_nn::Linear,
    linear2: candle_nn::Linear,
    hidden: usize,
}

/// The sinusoidal positions of the patch transformer `[T, E]` (sin half, then cos half).
fn positional_encoding(t: usize, e: usize) -> Vec<f32> {
    let mut out = vec![0f32; t * e];
    let half = e / 2;
    let l = -(10000f32.ln()) / e as f32;
    for p in 0..t {
        for i in 0..half {
            #[allow(clippy::cast_precision_loss)]
            let div = ((2 * i) as f32 * l).exp();
            #[allow(clippy::cast_precision_loss)]
            let v = p as f32 * div;
            out[p * e + i] = v.sin();
            out[p * e + half + i] = v.cos();
        }
    }
    out
}

impl Router {
    fn new(cfg: &ZoeDepthConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg
            .router()
            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let pt = vb.pp("patch_transformer");
        // The HF forward runs exactly four encoder layers.
        let layers = (0..4)
            .map(|i| RouterLayer::new(&d, pt.pp("transformer_encoder").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let mc = vb.pp("mlp_classifier");
        Ok(Self {
            embedding: Conv2d::pointwise(
                cfg.bottleneck_features,
                d.hidden,
                pt.pp("embedding_convPxP"),
            )?,
            layers,
            linear1: linear(128, 128, true, mc.pp("linear1"))?,
            linear2: linear(128, 2, true, mc.pp("linear2"))?,
            hidden: d.hidden,
        })
    }

    /// Bottleneck `[B, C, h, w]` -> domain logits `[B, 2]`.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let e = self.embedding.forward(x)?.flatten_from(2)?; // [B, E, hw]
        let (b, ee, n) = e.dims3()?;
        let e = e.pad_with_zeros(2, 1, 0)?.transpose(1, 2)?; // [B, hw+1, E]
        let pos = Tensor::from_vec(positional_encoding(n + 1, ee), (1, n + 1, ee), x.device())?
            .to_dtype(x.dtype())?;
        let mut h = e.broadcast_add(&pos)?.contiguous()?;
        for l in &self.layers {
            h = l.forward(&h)?;
        }
        let cls = h.narrow(1, 0, 1)?.reshape((b, self.hidden))?;
        self.linear2.forward(&self.linear1.forward(&cls)?.relu()?)
    }
}

/// The metric head: one bin head, or several and the router.
#[derive(Debug, Clone)]
pub struct MetricHead {
    conv2: Conv2d,
    seed_projector: Projector,
    projectors: Vec<Projector>,
    heads: Vec<BinHead>,
    router: Option<Router>,
    /// Single-head models condition on the relative depth too.
    concat_relative: bool,
}

/// Depth and, with a router, the domain logits.
#[derive(Debug, Clone)]
pub struct MetricOutput {
    /// Metric depth `[B, 1, H, W]`.
    pub depth: Tensor,
    /// Router logits `[B, 2]` (several heads only).
    pub domain_logits: Option<Tensor>,
}

impl MetricHead {
    /// Loads `metric_head.*`.
    pub fn new(cfg: &ZoeDepthConfig, vb: VarBuilder) -> Result<Self> {
        let bf = cfg.bottleneck_features;
        let emb = cfg.bin_embedding_dim;
        let multi = cfg.multi_head();
        let mlp = if multi { emb / 2 } else { 128 };
        let seed_mlp = if multi { emb / 2 } else { 256 };
        let mean = cfg.attractor_kind == "mean";
        let make_head = |bc: &BinConfiguration, vb_seed: VarBuilder, vb_att: VarBuilder, vb_clb| {
            let seed = Projector::new(bf, bc.n_bins, seed_mlp, vb_seed)?;
            let attractors = (0..4)
                .map(|i| {
                    // With several heads HF passes the stage's count as `n_bins`, so every
                    // attractor layer keeps the default 16 attractors.
                    let n = if multi {
                        16
                    } else {
                        cfg.num_attractors.get(i).copied().unwrap_or(1)
                    };
                    Ok(Attractor {
                        mlp: Projector::new(emb, n, emb, vb_att.pp(i))?,
                        mean,
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            let (cin, factor) = if multi {
                (cfg.num_relative_features, 4)
            } else {
                (cfg.num_relative_features + 1, 2)
            };
            let conditional_log_binomial =
                ConditionalLogBinomial::new(cfg, cin, emb, bc.n_bins, factor, vb_clb)?;
            Ok::<_, candle_core::Error>(BinHead {
                seed,
                attractors,
                conditional_log_binomial,
            })
        };
        let heads = if multi {
            cfg.bin_configurations
                .iter()
                .map(|bc| {
                    let name = bc.name.clone().unwrap_or_default();
                    make_head(
                        bc,
                        vb.pp("seed_bin_regressors").pp(&name),
                        vb.pp("attractors").pp(&name),
                        vb.pp("conditional_log_binomial").pp(&name),
                    )
                })
                .collect::<Result<Vec<_>>>()?
        } else {
            let bc = cfg
                .bin_configurations
                .first()
                .ok_or_else(|| candle_core::Error::Msg("no bin configuration".into()))?;
            vec![make_head(
                bc,
                vb.pp("seed_bin_regressor"),
                vb.pp("attractors"),
                vb.pp("conditional_log_binomial"),
            )?]
        };
        let projectors = (0..4)
            .map(|i| Projector::new(cfg.fusion_hidden_size, emb, mlp, vb.pp("projectors").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            conv2: Conv2d::pointwise(bf, bf, vb.pp("conv2"))?,
            seed_projector: Projector::new(bf, emb, mlp, vb.pp("seed_projector"))?,
            projectors,
            heads,
            router: if multi {
                Some(Router::new(cfg, vb)?)
            } else {
                None
            },
            concat_relative: !multi,
        })
    }

    /// The index of the head the router picks for the batch (argmax of the summed logits).
    fn pick(logits: &Tensor) -> Result<usize> {
        let v: Vec<f32> = logits.sum(0)?.to_dtype(DType::F32)?.to_vec1()?;
        let mut best = 0;
        for (i, &x) in v.iter().enumerate() {
            if x > v[best] {
                best = i;
            }
        }
        Ok(best)
    }

    /// Relative features `[B, R, H, W]`, bottleneck, fused maps (lowest resolution first) and
    /// relative depth `[B, 1, H, W]` -> metric depth.
    pub fn forward(
        &self,
        features: &Tensor,
        bottleneck: &Tensor,
        fused: &[Tensor],
        relative_depth: &Tensor,
    ) -> Result<MetricOutput> {
        let x = self.conv2.forward(bottleneck)?;
        let (head, domain_logits) = match &self.router {
            Some(r) => {
                let logits = r.forward(&x)?;
                let i = Self::pick(&logits)?;
                (self.heads.get(i), Some(logits))
            }
            None => (self.heads.first(), None),
        };
        let head = head.ok_or_else(|| candle_core::Error::Msg("router picked no head".into()))?;
        let mut prev_bin = softplus(&head.seed.forward(&x)?)?;
        let mut prev_emb = self.seed_projector.forward(&x)?;
        for ((proj, att), feat) in self.projectors.iter().zip(&head.attractors).zip(fused) {
            let emb = proj.forward(feat)?;
            prev_bin = att.forward(&emb, &prev_bin, &prev_emb)?;
            prev_emb = emb;
        }
        let last = if self.concat_relative {
            Tensor::cat(&[features, &resize_like(relative_depth, features)?], 1)?
        } else {
            features.clone()
        };
        let emb = resize_like(&prev_emb, &last)?;
        let centres = resize_like(&prev_bin, &last)?;
        let depth = head
            .conditional_log_binomial
            .expected_depth(&last, &emb, &centres)?;
        Ok(MetricOutput {
            depth,
            domain_logits,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rand(shape: (usize, usize, usize, usize), lo: f32) -> Tensor {
        let d = candle_core::Device::Cpu;
        (Tensor::rand(0f32, 1.0, shape, &d).unwrap() * 3.0)
            .unwrap()
            .affine(1.0, f64::from(lo))
            .unwrap()
    }

    #[test]
    fn the_device_paths_match_the_host_loops() {
        let (a, c) = (rand((2, 3, 4, 5), 0.0), rand((2, 6, 4, 5), 0.0));
        for mean in [true, false] {
            let d = crate::ops::max_abs_diff(
                &attract(&a, &c, mean).unwrap(),
                &attract_tensor(&a, &c, mean).unwrap(),
            )
            .unwrap();
            assert!(d < 1e-5, "attract mean={mean}: {d}");
        }
        let dist = LogBinomial::new(6, 0.0212, 50.0);
        let pt = rand((2, 4, 4, 5), 0.01);
        let host = dist.expectation_host(&pt, &c).unwrap();
        let dev = dist.expectation(&pt, &c).unwrap();
        let d = crate::ops::max_abs_diff(&host, &dev).unwrap();
        assert!(d < 1e-4, "expected depth: {d}");
    }

    #[test]
    fn log_binom_is_stirling_with_eps() {
        // log C(3, 1) by Stirling: 3 ln 3 - 0 - 2 ln 2.
        let v = log_binom(3.0, 1.0);
        assert!(
            (v - (3f32 * 3f32.ln() - 2.0 * 2f32.ln())).abs() < 1e-4,
            "{v}"
        );
        let pe = positional_encoding(2, 4);
        assert_eq!(&pe[..4], &[0.0, 0.0, 1.0, 1.0]);
    }
}
