//! MovieLens ratings as a catalog: item embeddings and real users' starting interests.

use super::ItemCatalog;
use crate::config::{check, params};
use crate::env::{ActionSet, EnvError};
use nalgebra::{DMatrix, SymmetricEigen};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

params! {
    /// Where the MovieLens data lies, and the rank its ratings are factorized at.
    pub struct MovieLensParams {
        data_dir: String = String::new(), check::type_only,
            "`recsim-data`: the MovieLens directory (ml-100k or ml-latest-small layout)";
        factor_rank: usize = 16, check::positive_count,
            "`recsim-data`: the rank of the ratings factorization (the item and user embeddings)";
    }
}

pub(super) fn data_error(message: String) -> EnvError {
    EnvError::Invalid {
        env: "recsim-data".into(),
        message,
    }
}

pub(super) const EXPECTED: &str = "a MovieLens directory holding u.item and u.data (ml-100k) or movies.csv \
                        and ratings.csv (ml-latest-small)";

/// Movies with their genres, and ratings, from a MovieLens directory.
pub struct MovieLens {
    /// Per movie, a 0/1 flag per genre.
    pub(super) genres: Vec<Vec<f32>>,
    /// (user, movie, rating), dense indices.
    pub(super) ratings: Vec<(usize, usize, f32)>,
    pub(super) users: usize,
}

impl MovieLens {
    pub fn load(dir: &Path) -> Result<Self, EnvError> {
        if dir.as_os_str().is_empty() {
            return Err(data_error(format!("needs --set data_dir=PATH, {EXPECTED}")));
        }
        let has = |f: &str| dir.join(f).is_file();
        if has("u.item") && has("u.data") {
            Self::load_100k(dir)
        } else if has("movies.csv") && has("ratings.csv") {
            Self::load_latest(dir)
        } else {
            Err(data_error(format!(
                "data_dir {} is not {EXPECTED}",
                dir.display()
            )))
        }
    }

    pub(super) fn read(path: &Path) -> Result<String, EnvError> {
        // ml-100k is Latin-1: read bytes, keep what is not UTF-8 as replacement characters
        // (only titles have any, and titles are not used).
        std::fs::read(path)
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .map_err(|e| data_error(format!("{}: {e}", path.display())))
    }

    pub(super) fn load_100k(dir: &Path) -> Result<Self, EnvError> {
        let items_path = dir.join("u.item");
        let mut ids = HashMap::new();
        let mut genres = Vec::new();
        for (line_no, line) in Self::read(&items_path)?.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split('|').collect();
            let bad = || {
                data_error(format!(
                    "{}:{}: expected `id|title|date|video date|url|` and 19 genre flags",
                    items_path.display(),
                    line_no + 1
                ))
            };
            if fields.len() < 6 {
                return Err(bad());
            }
            let id: u64 = fields[0].trim().parse().map_err(|_| bad())?;
            let flags = fields[5..]
                .iter()
                .map(|f| f.trim().parse::<f32>().map_err(|_| bad()))
                .collect::<Result<Vec<_>, _>>()?;
            ids.insert(id, genres.len());
            genres.push(flags);
        }
        let ratings_path = dir.join("u.data");
        let ratings = Self::ratings(&ratings_path, '\t', false, &ids)?;
        Self::new(genres, ratings)
    }

    pub(super) fn load_latest(dir: &Path) -> Result<Self, EnvError> {
        let movies_path = dir.join("movies.csv");
        let mut ids = HashMap::new();
        let mut names: Vec<String> = Vec::new();
        let mut movie_genres: Vec<Vec<usize>> = Vec::new();
        for (line_no, line) in Self::read(&movies_path)?.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            // movieId,title,genres: the title may hold quoted commas, the others cannot.
            let (id, rest) = line.split_once(',').unwrap_or((line, ""));
            let genre_field = rest.rsplit_once(',').map(|(_, g)| g);
            let id: Option<u64> = id.trim().parse().ok();
            let (Some(id), Some(genre_field)) = (id, genre_field) else {
                return Err(data_error(format!(
                    "{}:{}: expected `movieId,title,genres`",
                    movies_path.display(),
                    line_no + 1
                )));
            };
            let mut list = Vec::new();
            for g in genre_field.trim().split('|') {
                let index = match names.iter().position(|n| n == g) {
                    Some(i) => i,
                    None => {
                        names.push(g.to_string());
                        names.len() - 1
                    }
                };
                list.push(index);
            }
            ids.insert(id, movie_genres.len());
            movie_genres.push(list);
        }
        let genres = movie_genres
            .iter()
            .map(|list| {
                let mut flags = vec![0.0; names.len()];
                for g in list {
                    flags[*g] = 1.0;
                }
                flags
            })
            .collect();
        let ratings_path = dir.join("ratings.csv");
        let ratings = Self::ratings(&ratings_path, ',', true, &ids)?;
        Self::new(genres, ratings)
    }

    /// `user<sep>movie<sep>rating<sep>...` lines; users get dense indices in order of appearance.
    pub(super) fn ratings(
        path: &Path,
        sep: char,
        header: bool,
        ids: &HashMap<u64, usize>,
    ) -> Result<Vec<(u64, usize, f32)>, EnvError> {
        let mut out = Vec::new();
        for (line_no, line) in Self::read(path)?
            .lines()
            .enumerate()
            .skip(usize::from(header))
        {
            if line.trim().is_empty() {
                continue;
            }
            let mut fields = line.split(sep).map(str::trim);
            let parsed = (|| {
                let user: u64 = fields.next()?.parse().ok()?;
                let movie: u64 = fields.next()?.parse().ok()?;
                let rating: f32 = fields.next()?.parse().ok()?;
                Some((user, movie, rating))
            })();
            let Some((user, movie, rating)) = parsed else {
                return Err(data_error(format!(
                    "{}:{}: expected user, movie and rating",
                    path.display(),
                    line_no + 1
                )));
            };
            let Some(&movie) = ids.get(&movie) else {
                return Err(data_error(format!(
                    "{}:{}: movie {movie} is not in the movie list",
                    path.display(),
                    line_no + 1
                )));
            };
            out.push((user, movie, rating));
        }
        Ok(out)
    }

    pub(super) fn new(
        genres: Vec<Vec<f32>>,
        raw: Vec<(u64, usize, f32)>,
    ) -> Result<Self, EnvError> {
        if genres.len() < 2 || raw.is_empty() {
            return Err(data_error(
                "the data has fewer than 2 movies or no ratings".into(),
            ));
        }
        let mut users = HashMap::new();
        let ratings = raw
            .into_iter()
            .map(|(u, m, r)| {
                let next = users.len();
                (*users.entry(u).or_insert(next), m, r)
            })
            .collect();
        Ok(Self {
            genres,
            ratings,
            users: users.len(),
        })
    }

    pub fn movies(&self) -> usize {
        self.genres.len()
    }

    /// Items and users from a rank-`rank` factorization of the centred ratings (zero where
    /// unrated): R ~ P Q^T with P = U sqrt(S), Q = V sqrt(S), from the eigenvectors of R R^T;
    /// both scaled together into [-1, 1].
    pub fn catalog(&self, rank: usize) -> ItemCatalog {
        let (u, m) = (self.users, self.movies());
        let mean =
            self.ratings.iter().map(|r| f64::from(r.2)).sum::<f64>() / self.ratings.len() as f64;
        let mut r = DMatrix::<f64>::zeros(u, m);
        for &(user, movie, rating) in &self.ratings {
            r[(user, movie)] = f64::from(rating) - mean;
        }
        let eigen = SymmetricEigen::new(&r * r.transpose());
        let mut order: Vec<usize> = (0..u).collect();
        order.sort_by(|a, b| eigen.eigenvalues[*b].total_cmp(&eigen.eigenvalues[*a]));
        let rank = rank.min(u);
        let mut users = DMatrix::<f64>::zeros(u, rank);
        let mut items = DMatrix::<f64>::zeros(m, rank);
        for (c, &k) in order.iter().take(rank).enumerate() {
            let sigma = eigen.eigenvalues[k].max(0.0).sqrt();
            if sigma <= 1e-12 {
                continue;
            }
            let uk = eigen.eigenvectors.column(k);
            let vk = r.transpose() * uk / sigma;
            users.set_column(c, &(uk * sigma.sqrt()));
            items.set_column(c, &(vk * sigma.sqrt()));
        }
        let scale = users.amax().max(items.amax()).max(1e-12);
        let to_f32 = |x: &DMatrix<f64>| -> Vec<f32> {
            // Row-major rows of `rank`.
            (0..x.nrows())
                .flat_map(|i| (0..rank).map(move |c| (x[(i, c)] / scale) as f32))
                .collect()
        };
        let embeddings = to_f32(&items);
        let genre_dims = self.genres[0].len();
        let mut features = Vec::with_capacity(m * (genre_dims + rank));
        for (movie, flags) in self.genres.iter().enumerate() {
            features.extend_from_slice(flags);
            features.extend_from_slice(&embeddings[movie * rank..(movie + 1) * rank]);
        }
        ItemCatalog {
            dim: rank,
            set: Arc::new(ActionSet::min_max_scaled(features, genre_dims + rank)),
            users: to_f32(&users),
            embeddings,
            quality: Vec::new(),
        }
    }
}
