//! Appearance domains: the sun and the colours of the same layout in two seasons.

use super::noise::unit;

/// One way of seeing a scene. `Summer` plays the satellite map, `Autumn` what the
/// drone sees months later: other crops and vegetation colours, another sun
/// (so other shadows), other cars.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Domain {
    Summer,
    Autumn,
}

impl Domain {
    pub const ALL: [Domain; 2] = [Domain::Summer, Domain::Autumn];

    pub fn name(self) -> &'static str {
        match self {
            Domain::Summer => "summer",
            Domain::Autumn => "autumn",
        }
    }

    /// Bit index of the domain in [`super::layout::Car::domains`].
    pub fn index(self) -> u8 {
        match self {
            Domain::Summer => 0,
            Domain::Autumn => 1,
        }
    }

    pub fn sun(self) -> Sun {
        match self {
            // Late-morning satellite pass in June.
            Domain::Summer => Sun::new(152.0, 58.0, 0.42),
            // Mid-afternoon flight in October: low sun, long shadows, more sky light.
            Domain::Autumn => Sun::new(222.0, 27.0, 0.5),
        }
    }
}

/// Sun position and the share of light that still reaches a shadowed surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sun {
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub ambient: f64,
    /// Horizontal unit vector towards the sun, scene axes (x east, y south).
    pub toward: [f64; 2],
    pub tan_elevation: f64,
    /// Unit 3-D vector towards the sun (x east, y south, z up).
    pub vec3: [f64; 3],
}

impl Sun {
    pub fn new(azimuth_deg: f64, elevation_deg: f64, ambient: f64) -> Self {
        let (sa, ca) = azimuth_deg.to_radians().sin_cos();
        let (se, ce) = elevation_deg.to_radians().sin_cos();
        Self {
            azimuth_deg,
            elevation_deg,
            ambient,
            toward: [sa, -ca],
            tan_elevation: se / ce,
            vec3: [sa * ce, -ca * ce, se],
        }
    }

    /// Brightness of a surface with unit normal `n` relative to flat lit ground (1.0).
    #[inline]
    pub fn lambert(&self, n: [f64; 3]) -> f64 {
        let d = (n[0] * self.vec3[0] + n[1] * self.vec3[1] + n[2] * self.vec3[2]).max(0.0);
        self.ambient + (1.0 - self.ambient) * d / self.vec3[2]
    }

    /// Colour multiplier of a fully shadowed surface.
    pub fn shadow_tint(&self) -> [f32; 3] {
        let a = self.ambient as f32;
        // Sky light is bluish.
        [a * 0.92, a * 0.97, a * 1.12]
    }
}

/// Crops of the parcels; each has a look per domain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Crop {
    Wheat,
    Barley,
    Rapeseed,
    Maize,
    Potato,
    Beet,
    Grass,
    Fallow,
    Bare,
}

impl Crop {
    pub fn for_strip_farm(h: u64) -> Crop {
        match unit(h) {
            r if r < 0.22 => Crop::Wheat,
            r if r < 0.34 => Crop::Barley,
            r if r < 0.44 => Crop::Rapeseed,
            r if r < 0.56 => Crop::Maize,
            r if r < 0.66 => Crop::Potato,
            r if r < 0.72 => Crop::Beet,
            r if r < 0.84 => Crop::Grass,
            r if r < 0.92 => Crop::Fallow,
            _ => Crop::Bare,
        }
    }

    pub fn for_large_farm(h: u64) -> Crop {
        match unit(h) {
            r if r < 0.30 => Crop::Wheat,
            r if r < 0.50 => Crop::Rapeseed,
            r if r < 0.72 => Crop::Maize,
            r if r < 0.82 => Crop::Beet,
            _ => Crop::Bare,
        }
    }
}

/// What a parcel looks like in one domain: a surface and its texture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    /// Closed canopy of a cereal-like crop: tone, tramlines.
    Cereal { colour: [f32; 3] },
    /// Plants in rows over soil: row spacing (m), plant cover share.
    Rows {
        plant: [f32; 3],
        soil: [f32; 3],
        spacing_m: f64,
        cover: f64,
    },
    /// Grass with mowing stripes of the given contrast.
    Grass { colour: [f32; 3], stripes: f32 },
    /// Mottled weeds and dried grass.
    Mottled { a: [f32; 3], b: [f32; 3] },
    /// Soil: ploughed (furrows and lands) when `ploughed`, else harrowed.
    Soil { colour: [f32; 3], ploughed: bool },
    /// Harvested cereal: straw with swaths along the rows.
    Stubble { colour: [f32; 3] },
}

/// The look of crop `crop` in `domain`; `h` picks the autumn state of the parcel.
pub fn surface(crop: Crop, domain: Domain, h: u64) -> Surface {
    let r = unit(h.rotate_left(40));
    let soil_dry = [150.0, 124.0, 96.0];
    let soil_wet = [104.0, 82.0, 64.0];
    match domain {
        Domain::Summer => match crop {
            Crop::Wheat => Surface::Cereal {
                colour: if r < 0.5 {
                    [150.0, 158.0, 78.0]
                } else {
                    [182.0, 168.0, 98.0]
                },
            },
            Crop::Barley => Surface::Cereal {
                colour: [196.0, 178.0, 112.0],
            },
            Crop::Rapeseed => Surface::Cereal {
                colour: [96.0, 118.0, 58.0],
            },
            Crop::Maize => Surface::Rows {
                plant: [68.0, 112.0, 44.0],
                soil: soil_dry,
                spacing_m: 0.75,
                cover: 0.55,
            },
            Crop::Potato => Surface::Rows {
                plant: [62.0, 104.0, 48.0],
                soil: soil_dry,
                spacing_m: 0.75,
                cover: 0.7,
            },
            Crop::Beet => Surface::Rows {
                plant: [74.0, 124.0, 54.0],
                soil: soil_dry,
                spacing_m: 0.5,
                cover: 0.8,
            },
            Crop::Grass => Surface::Grass {
                colour: [98.0, 140.0, 62.0],
                stripes: 0.07,
            },
            Crop::Fallow => Surface::Mottled {
                a: [118.0, 134.0, 74.0],
                b: [150.0, 146.0, 96.0],
            },
            Crop::Bare => Surface::Soil {
                colour: soil_dry,
                ploughed: r < 0.6,
            },
        },
        Domain::Autumn => match crop {
            Crop::Wheat | Crop::Barley => {
                if r < 0.45 {
                    Surface::Stubble {
                        colour: [188.0, 172.0, 128.0],
                    }
                } else if r < 0.8 {
                    Surface::Soil {
                        colour: soil_wet,
                        ploughed: true,
                    }
                } else {
                    Surface::Rows {
                        plant: [96.0, 128.0, 62.0],
                        soil: soil_wet,
                        spacing_m: 0.15,
                        cover: 0.35,
                    }
                }
            }
            Crop::Rapeseed => {
                if r < 0.55 {
                    Surface::Cereal {
                        colour: [72.0, 118.0, 52.0],
                    }
                } else {
                    Surface::Soil {
                        colour: [118.0, 96.0, 74.0],
                        ploughed: false,
                    }
                }
            }
            Crop::Maize => {
                if r < 0.5 {
                    Surface::Rows {
                        plant: [170.0, 150.0, 96.0],
                        soil: soil_wet,
                        spacing_m: 0.75,
                        cover: 0.75,
                    }
                } else {
                    Surface::Stubble {
                        colour: [150.0, 130.0, 96.0],
                    }
                }
            }
            Crop::Potato => Surface::Soil {
                colour: [128.0, 104.0, 82.0],
                ploughed: false,
            },
            Crop::Beet => {
                if r < 0.6 {
                    Surface::Rows {
                        plant: [58.0, 96.0, 48.0],
                        soil: soil_wet,
                        spacing_m: 0.5,
                        cover: 0.85,
                    }
                } else {
                    Surface::Soil {
                        colour: [120.0, 98.0, 78.0],
                        ploughed: false,
                    }
                }
            }
            Crop::Grass => Surface::Grass {
                colour: [112.0, 128.0, 66.0],
                stripes: 0.03,
            },
            Crop::Fallow => Surface::Mottled {
                a: [146.0, 132.0, 92.0],
                b: [112.0, 110.0, 70.0],
            },
            Crop::Bare => {
                if r < 0.5 {
                    Surface::Soil {
                        colour: [112.0, 90.0, 70.0],
                        ploughed: false,
                    }
                } else {
                    Surface::Rows {
                        plant: [90.0, 124.0, 60.0],
                        soil: soil_wet,
                        spacing_m: 0.15,
                        cover: 0.3,
                    }
                }
            }
        },
    }
}

/// Grass of field margins, verges and lawns.
pub fn verge_grass(domain: Domain) -> [f32; 3] {
    match domain {
        Domain::Summer => [96.0, 132.0, 60.0],
        Domain::Autumn => [118.0, 124.0, 66.0],
    }
}

/// Crown colour of a deciduous tree; `r` in [0, 1) picks its autumn colour (a
/// smooth function of position keeps species in patches, as in real stands).
pub fn deciduous(domain: Domain, r: f64) -> [f32; 3] {
    match domain {
        Domain::Summer => {
            let k = r as f32;
            [66.0 + 16.0 * k, 98.0 + 14.0 * k, 44.0 + 8.0 * k]
        }
        Domain::Autumn => match r {
            r if r < 0.3 => [178.0, 150.0, 66.0],
            r if r < 0.5 => [168.0, 108.0, 54.0],
            r if r < 0.7 => [136.0, 102.0, 64.0],
            _ => [98.0, 110.0, 54.0],
        },
    }
}

pub fn conifer(domain: Domain) -> [f32; 3] {
    match domain {
        Domain::Summer => [44.0, 72.0, 42.0],
        Domain::Autumn => [40.0, 62.0, 40.0],
    }
}

pub fn water(domain: Domain) -> [f32; 3] {
    match domain {
        Domain::Summer => [44.0, 68.0, 74.0],
        Domain::Autumn => [58.0, 70.0, 66.0],
    }
}

/// Final colour grade of the domain (the camera/sensor): RGB in, RGB out.
#[inline]
pub fn grade(domain: Domain, c: [f32; 3]) -> [f32; 3] {
    match domain {
        // Satellite: a little haze lifts the blacks and flattens contrast.
        Domain::Summer => [c[0] * 0.93 + 14.0, c[1] * 0.93 + 15.0, c[2] * 0.93 + 18.0],
        // Drone camera: warmer white balance, more contrast.
        Domain::Autumn => {
            let m = (c[0] + c[1] + c[2]) / 3.0;
            let sat = 1.1;
            let f = |v: f32, k: f32| ((m + (v - m) * sat - 128.0) * 1.08 + 128.0) * k;
            [f(c[0], 1.04), f(c[1], 1.0), f(c[2], 0.92)]
        }
    }
}
